"""Showing frames in pyvista: one frame, several side by side, the Gouraud
colours on a live 3D mesh, and an interactive viewer that re-renders through
clshade whenever the camera moves.

Everything takes ``off_screen`` (pyvista's: draw without a window) and
``screenshot`` (a PNG path; pyvista's convention: with a screenshot path and
no ``off_screen`` given, nothing is shown and the file is written).  Off
screen, or with a screenshot, the functions return the window's pixels as an
(H, W, 3) uint8 array, so that tests and scripts can check what was drawn.
Frames are shown as RGB; their alpha is ignored.  The pixels come back as a
:class:`Pixels` array, which Jupyter shows inline.  Asking for a window where
there is no display (no DISPLAY or WAYLAND_DISPLAY on Linux) raises
:class:`NoDisplayError`, which says to draw off screen instead.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from . import validate as v
from .errors import ValidationError
from .scene import Camera, Material, Mesh, Object, PointLight, Scene, SpotLight

#: Largest window compare() opens by default (pixels); larger panels are scaled down.
MAX_WINDOW = (2400, 1200)


class NoDisplayError(RuntimeError):
    """A window was asked for where there is no display to open it on."""


class Pixels(np.ndarray):
    """(H, W, 3) uint8 window pixels, as returned off screen: a numpy array
    that Jupyter shows inline as a PNG (``_repr_png_``)."""

    def _repr_png_(self) -> bytes:
        import io
        from PIL import Image
        out = io.BytesIO()
        Image.fromarray(np.ascontiguousarray(np.asarray(self, dtype=np.uint8)), mode="RGB").save(out, format="PNG")
        return out.getvalue()


def has_display() -> bool:
    """Whether a window can open: on Linux and other X11/Wayland systems, DISPLAY
    or WAYLAND_DISPLAY must be set (VTK would otherwise fall back to drawing
    off screen and show nothing, silently); macOS and Windows always have one."""
    import os
    import sys
    if sys.platform.startswith(("darwin", "win", "cygwin")):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _check_display(off_screen: bool) -> None:
    if not off_screen and not has_display():
        raise NoDisplayError("no display: a window cannot open here (neither DISPLAY nor WAYLAND_DISPLAY is set); "
                             "draw off screen instead: `clshade view SCENE --screenshot PATH`, or in Python "
                             "off_screen=True (returns the pixels) or screenshot=PATH")


# -- images ----------------------------------------------------------------------

def _as_image(name: str, image) -> np.ndarray:
    """(H, W, 3) uint8 RGB, or (H, W) float64 scalar map, of a Frame or an array."""
    from .frame import Frame
    if isinstance(image, Frame):
        return image.to_uint8()[..., :3]
    arr = np.asarray(image)
    if arr.ndim == 2:
        if not np.issubdtype(arr.dtype, np.number) or not np.all(np.isfinite(arr)):
            raise ValidationError(f"{name}: expected a finite (H, W) scalar map")
        return arr.astype(np.float64)
    if arr.ndim != 3 or arr.shape[2] not in (3, 4) or arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ValidationError(f"{name}: expected a clshade.Frame, an (H, W, 3|4) image or an (H, W) "
                              f"scalar map, got {type(image).__name__} of shape {arr.shape}")
    if arr.dtype == np.uint8:
        return np.ascontiguousarray(arr[..., :3])
    if not np.issubdtype(arr.dtype, np.number) or not np.all(np.isfinite(arr)):
        raise ValidationError(f"{name}: expected finite numbers in [0, 1] or uint8")
    return np.floor(np.clip(arr[..., :3], 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def error_map(a, b) -> np.ndarray:
    """Per-pixel max |a - b| over R, G, B: (H, W) float32.

    a, b: clshade.Frame or (H, W, 3|4) float arrays of the same size (e.g.
    the Gouraud and the Phong frame of one scene)."""
    from .frame import Frame
    ca = a.color if isinstance(a, Frame) else v.finite_array("a", a, (None, None, None))
    cb = b.color if isinstance(b, Frame) else v.finite_array("b", b, (None, None, None))
    if ca.ndim != 3 or ca.shape[2] < 3 or ca.shape[:2] != cb.shape[:2] or cb.ndim != 3 or cb.shape[2] < 3:
        raise ValidationError(f"a, b: expected two (H, W, 3|4) images of one size, got {ca.shape} and {cb.shape}")
    return np.abs(ca[..., :3].astype(np.float64) - cb[..., :3]).max(axis=-1).astype(np.float32)


def _image_data(image: np.ndarray):
    """A pyvista.ImageData with one cell per pixel, row 0 at the top (VTK's y points up)."""
    import pyvista as pv
    h, w = image.shape[:2]
    image_data = getattr(pv, "ImageData", None) or pv.UniformGrid     # renamed in pyvista 0.43
    grid = image_data(dimensions=(w + 1, h + 1, 1), spacing=(1.0, 1.0, 1.0), origin=(0.0, 0.0, 0.0))
    flipped = image[::-1]
    if image.ndim == 3:
        grid.cell_data["rgb"] = flipped.reshape(-1, 3)
    else:
        grid.cell_data["value"] = flipped.reshape(-1)
    return grid


def _fit(plotter, w: int, h: int) -> None:
    """Parallel camera on the current subplot, showing the w x h image whole and centred."""
    cam = plotter.camera
    cam.parallel_projection = True
    cam.focal_point = (w / 2.0, h / 2.0, 0.0)
    cam.position = (w / 2.0, h / 2.0, max(w, h) * 2.0)
    cam.up = (0.0, 1.0, 0.0)
    vw, vh = plotter.renderer.GetSize() if plotter.renderer.GetSize()[1] else (w, h)
    aspect = vw / vh if vh else w / h
    cam.parallel_scale = max(h / 2.0, w / (2.0 * aspect))
    plotter.renderer.ResetCameraClippingRange()


def _add_image(plotter, image: np.ndarray, title: str | None, *, cmap: str = "inferno",
               panel_height: int | None = None) -> None:
    """Draw image (RGB uint8, or a scalar map with a colour bar) and its title in the current subplot."""
    grid = _image_data(image)
    text_size = max(7, min(18, (panel_height or image.shape[0]) // 18))
    if image.ndim == 3:
        plotter.add_mesh(grid, scalars="rgb", rgb=True, lighting=False, show_scalar_bar=False)
    else:
        peak = float(image.max()) if image.size else 0.0
        plotter.add_mesh(grid, scalars="value", cmap=cmap, clim=(0.0, peak if peak > 0 else 1.0),
                         lighting=False, show_scalar_bar=True,
                         scalar_bar_args=dict(title=" " * (1 + len(plotter.scalar_bars)), vertical=True,
                                              position_x=0.88, position_y=0.08, width=0.08, height=0.75,
                                              color="white", fmt="%.2f", n_labels=3,
                                              label_font_size=text_size, title_font_size=text_size))
    if title:
        # a plain text actor at a fixed size (corner annotations scale with the text's length)
        top = 1.0 - 2.2 * text_size / (panel_height or image.shape[0])
        plotter.add_text(title, position=(0.02, max(top, 0.0)), viewport=True, font_size=text_size,
                         color="white", shadow=True)


def _plotter(off_screen, screenshot, window_size, shape=(1, 1), title=None):
    import pyvista as pv
    _quiet_vtk_log()
    if off_screen is None:
        off_screen = True if screenshot is not None else pv.OFF_SCREEN
    _check_display(bool(off_screen))        # before VTK makes a window it cannot show
    kwargs = dict(off_screen=bool(off_screen), window_size=[int(window_size[0]), int(window_size[1])],
                  shape=shape, border=False)
    if title:
        kwargs["title"] = title
    plotter = pv.Plotter(**kwargs)
    return plotter


def _finish(plotter, screenshot):
    """Show the window (blocking) or take the screenshot; returns pixels off-screen, else None."""
    if plotter.off_screen:
        plotter.render()
        img = plotter.screenshot(None if screenshot is None else str(screenshot), return_img=True)
        plotter.close()
        return np.ascontiguousarray(np.asarray(img)[..., :3]).view(Pixels)
    plotter.show(screenshot=None if screenshot is None else str(screenshot))
    return None


def _quiet_vtk_log():
    """Keep VTK's own logger from printing warnings such as 'bad X server connection'
    on headless machines, where it falls back to EGL or OSMesa by itself."""
    try:
        from vtkmodules.vtkCommonCore import vtkLogger
        vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_ERROR)
    except Exception:  # pragma: no cover - older VTK
        pass


def _window_size(name, value, default):
    if value is None:
        return default
    try:
        w, h = (int(x) for x in value)
    except Exception:
        raise ValidationError(f"{name}: expected (width, height) in pixels, got {value!r}") from None
    if w < 1 or h < 1:
        raise ValidationError(f"{name}: expected positive (width, height), got {value!r}")
    return w, h


def show(frame, title: str | None = None, *, off_screen: bool | None = None, screenshot=None,
         window_size=None):
    """Show one frame (a clshade.Frame or an (H, W, 3|4) image) in a pyvista window.

    The window is the frame's size (window_size=(W, H) overrides it) and shows
    it pixel for pixel.  Returns the window's pixels, (H, W, 3) uint8, when
    off-screen or writing a screenshot; otherwise None once the window closes."""
    image = _as_image("frame", frame)
    h, w = image.shape[:2]
    size = _window_size("window_size", window_size, (w, h))
    plotter = _plotter(off_screen, screenshot, size, title=title or "clshade")
    _add_image(plotter, image, title)
    _fit(plotter, w, h)
    return _finish(plotter, screenshot)


def compare(frames, titles=None, screenshot=None, *, off_screen: bool | None = None, window_size=None,
            cmap: str = "inferno"):
    """Frames side by side in one pyvista window, or written to one PNG.

    frames: a sequence (or a dict title -> frame) of clshade.Frame, (H, W, 3|4)
    images (float in [0, 1] or uint8) or (H, W) scalar maps such as
    :func:`error_map`; scalar maps are drawn with cmap and a colour bar.
    titles: one per frame (default: each Frame's shading).  screenshot: a PNG
    path; the window is not shown then (unless off_screen=False).
    window_size: (W, H) of the whole window; default: the panels at their own
    size, scaled down to fit MAX_WINDOW.  Returns the window's pixels,
    (H, W, 3) uint8, when off-screen or writing a screenshot, else None."""
    from .frame import Frame
    if isinstance(frames, dict):
        if titles is not None:
            raise ValidationError("titles: give titles either as the dict's keys or as titles, not both")
        titles, frames = list(frames.keys()), list(frames.values())
    if isinstance(frames, (Frame, np.ndarray)) or not hasattr(frames, "__len__"):
        raise ValidationError(f"frames: expected a sequence of frames, got {type(frames).__name__}")
    frames = list(frames)
    if not frames:
        raise ValidationError("frames: expected at least one frame, got none")
    images = [_as_image(f"frames[{i}]", f) for i, f in enumerate(frames)]
    if titles is None:
        titles = [f.shading if isinstance(f, Frame) else None for f in frames]
    titles = list(titles)
    if len(titles) != len(images):
        raise ValidationError(f"titles: expected {len(images)} titles (one per frame), got {len(titles)}")
    n = len(images)
    pw = max(im.shape[1] for im in images)
    ph = max(im.shape[0] for im in images)
    scale = min(1.0, MAX_WINDOW[0] / (n * pw), MAX_WINDOW[1] / ph)
    size = _window_size("window_size", window_size,
                        (max(1, round(n * pw * scale)), max(1, round(ph * scale))))
    plotter = _plotter(off_screen, screenshot, size, shape=(1, n), title="clshade compare")
    for i, (image, title) in enumerate(zip(images, titles)):
        plotter.subplot(0, i)
        # text sized and placed for the panel as drawn (the window's height), not the image's own height
        _add_image(plotter, image, None if title is None else str(title), cmap=cmap, panel_height=size[1])
    for i, image in enumerate(images):     # fit once every subplot has its final size
        plotter.subplot(0, i)
        _fit(plotter, image.shape[1], image.shape[0])
    return _finish(plotter, screenshot)


# -- Gouraud colours on a live mesh ----------------------------------------------

def _light_to_eye(light, view: np.ndarray):
    """The light moved into eye space (what Renderer.shade_points expects)."""
    pos = view @ np.asarray(light.position, dtype=np.float64)
    if isinstance(light, SpotLight):
        direction = view[:3, :3] @ np.asarray(light.direction)
        return dataclasses.replace(light, position=tuple(pos), direction=tuple(direction))
    return dataclasses.replace(light, position=tuple(pos))


def vertex_colors(scene: Scene, renderer=None, *, specular: str = "blinn", precision: str = "float") -> list:
    """Gouraud's per-vertex colours of every object, seen from the scene's camera.

    The same lighting kernel as Renderer.render(shading='gouraud') (through
    Renderer.shade_points).  Returns one (V_i, 4) RGBA array per object,
    float32 (float64 for precision='double'), linear and unclamped."""
    from .geometry import eye_space_geometry
    from .plan import viewer_of
    from .render import Renderer
    if not isinstance(scene, Scene):
        raise ValidationError(f"scene: expected a clshade.Scene, got {type(scene).__name__}")
    renderer = renderer or Renderer()
    geom = eye_space_geometry(scene)
    lights = [_light_to_eye(light, scene.camera.view) for light in scene.lights]
    out = []
    start = 0
    for obj in scene.objects:
        stop = start + obj.mesh.n_vertices
        out.append(renderer.shade_points(geom.vertices[start:stop], geom.vertex_normals[start:stop],
                                         obj.material, lights, specular=specular, precision=precision,
                                         viewer=viewer_of(scene.camera)))
        start = stop
    return out


def _bounding_sphere(scene: Scene) -> tuple[np.ndarray, float]:
    from .transforms import transform_points
    pts = np.concatenate([transform_points(o.model, o.mesh.vertices) for o in scene.objects])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre = (lo + hi) / 2.0
    return centre, float(np.max(np.linalg.norm(pts - centre, axis=1)))


def default_scene(mesh: Mesh, material: Material | None = None, lights=None, camera: Camera | None = None,
                  model=None, background=(0.1, 0.1, 0.12, 1.0)) -> Scene:
    """A one-object scene around mesh: a camera on +z that frames it and a
    light above and behind the camera unless given."""
    if not isinstance(mesh, Mesh):
        raise ValidationError(f"mesh: expected a clshade.Mesh, got {type(mesh).__name__}")
    obj = Object(mesh, material, model)
    centre, radius = _bounding_sphere(Scene([obj], [], Camera.look_at((0, 0, 1), (0, 0, 0), (0, 1, 0))))
    radius = radius if radius > 0 else 1.0
    if camera is None:
        dist = radius / np.sin(np.radians(22.5)) * 1.1
        camera = Camera.look_at(centre + (0, 0, dist), centre, (0, 1, 0), near=dist * 0.01,
                                far=dist + 4 * radius)
    if lights is None:
        eye = np.asarray(camera.eye)
        lights = [PointLight(tuple(eye + np.asarray(camera.up) * radius * 2 + (radius, 0, 0)))]
    return Scene([obj], lights, camera, background)


def _apply_camera(plotter, camera: Camera) -> None:
    cam = plotter.camera
    cam.position = camera.eye
    cam.focal_point = camera.at
    cam.up = camera.up
    if camera.projection == "orthographic":
        cam.parallel_projection = True
        cam.parallel_scale = camera.height / 2.0
    else:
        cam.parallel_projection = False
        cam.view_angle = camera.fov_y
    cam.clipping_range = (camera.near, camera.far)


def show_gouraud(mesh, material: Material | None = None, lights=None, camera: Camera | None = None, *,
                 model=None, renderer=None, specular: str = "blinn", precision: str = "float",
                 window_size=(800, 600), off_screen: bool | None = None, screenshot=None):
    """The mesh in a live pyvista 3D view, coloured by clshade's per-vertex (Gouraud) lighting.

    mesh: a clshade.Mesh (with optional material, lights, camera and model
    matrix; defaults from :func:`default_scene`) or a whole clshade.Scene.
    The colours come from the OpenCL lighting kernel (:func:`vertex_colors`)
    for the scene's camera, are clamped to [0, 1] and are drawn unlit, so
    VTK only interpolates them over each triangle.  Turning the view shows
    those colours from elsewhere (the specular highlights stay where the
    scene's camera saw them).  The window starts at the scene's camera.
    Returns (H, W, 3) uint8 pixels when off-screen or writing a screenshot."""
    import pyvista as pv
    if isinstance(mesh, Scene):
        if material is not None or lights is not None or camera is not None or model is not None:
            raise ValidationError("mesh: with a Scene, give no material, lights, camera or model")
        scene = mesh
    else:
        scene = default_scene(mesh, material, lights, camera, model)
    size = _window_size("window_size", window_size, (800, 600))
    colors = vertex_colors(scene, renderer, specular=specular, precision=precision)
    plotter = _plotter(off_screen, screenshot, size, title="clshade gouraud")
    from .imageio_formats import display, quantize
    # encoded as Frame.to_uint8 encodes (sRGB), so the window looks like the rendered frame
    plotter.set_background(tuple(display(np.asarray(scene.background, np.float64)[None, None])[0, 0, :3]))
    for obj, rgba in zip(scene.objects, colors):
        pd = obj.mesh.to_pyvista(normals=False)
        pd = pd.transform(obj.model, inplace=False) if not np.array_equal(obj.model, np.eye(4)) else pd
        pd.point_data["gouraud"] = quantize(display(rgba[None]))[0, :, :3]
        plotter.add_mesh(pd, scalars="gouraud", rgb=True, lighting=False, interpolate_before_map=False,
                         show_scalar_bar=False)
    _apply_camera(plotter, scene.camera)
    plotter.camera_set = True
    return _finish(plotter, screenshot)


# -- the interactive viewer -----------------------------------------------------

class Viewer:
    """A pyvista window that shows the scene as clshade renders it, re-rendered
    whenever the camera moves (mouse, keys or code).

    scene: a clshade.Scene; renderer: a clshade.Renderer (default: a new one);
    shading, specular, precision, toon, rasterizer: as for Renderer.render
    (per-pixel Phong by default; checked here, before any window opens); samples: samples per
    pixel of the full-resolution frames (clshade.antialias; 1 while dragging);
    window_size: (W, H) in pixels; interactive_scale: the fraction
    of the window's resolution rendered while the mouse is dragging (the full
    resolution follows when it is released).

    The pyvista camera drives a clshade.Camera (eye, focal point, up, view
    angle or parallel scale; near and far fitted to the scene).  Each VTK
    render after a camera change first renders a clshade frame and puts it
    in the window's background.  ``frames`` counts clshade renders and
    ``last_frame`` is the most recent clshade.Frame."""

    def __init__(self, scene: Scene, renderer=None, *, shading: str = "phong", specular: str = "blinn",
                 precision: str = "float", toon=True, rasterizer: str | None = None, window_size=(800, 600),
                 off_screen: bool | None = None, interactive_scale: float = 0.5, outline=None,
                 samples: int = 1):
        from .render import Renderer
        from . import validate as v
        from .antialias import grid_factor
        grid_factor(samples)
        self.samples = int(samples)         # antialiasing of the full-resolution frames
        if not isinstance(scene, Scene):
            raise ValidationError(f"scene: expected a clshade.Scene, got {type(scene).__name__}")
        self.interactive_scale = v.scalar("interactive_scale", interactive_scale, minimum=0.0,
                                          maximum=1.0, exclusive_minimum=True)
        self.scene = scene
        self.renderer = renderer or Renderer()
        self.options = dict(shading=shading, specular=specular, precision=precision, toon=toon,
                            rasterizer=rasterizer, outline=outline)
        self.renderer.settings(**self.options)      # every setting checked now, not at the first frame
        self.frames = 0
        self.last_frame = None
        self._dirty = True
        self._interacting = False
        self._centre, self._radius = _bounding_sphere(scene)
        size = _window_size("window_size", window_size, (800, 600))
        self.plotter = _plotter(off_screen, None, size, title="clshade viewer")
        self._setup()

    def _setup(self) -> None:
        from vtkmodules.vtkRenderingCore import vtkTexture
        p = self.plotter
        _apply_camera(p, self.scene.camera)
        p.camera_set = True
        self._texture = vtkTexture()
        self._texture.InterpolateOff()
        ren = p.renderer
        ren.SetBackground(*self.scene.background[:3])
        ren.SetBackgroundTexture(self._texture)
        ren.TexturedBackgroundOn()
        p.camera.AddObserver("ModifiedEvent", self._on_camera_modified)
        p.render_window.AddObserver("WindowResizeEvent", self._on_camera_modified)   # new size, new aspect
        ren.AddObserver("StartEvent", self._on_render_start)
        if p.iren is not None:
            style = p.iren.interactor.GetInteractorStyle()
            if style is not None:
                style.AddObserver("StartInteractionEvent", self._on_start_interaction)
                style.AddObserver("EndInteractionEvent", self._on_end_interaction)

    # events
    def _on_camera_modified(self, *_):
        self._dirty = True

    def _on_start_interaction(self, *_):
        self._interacting = True

    def _on_end_interaction(self, *_):
        self._interacting = False
        self._dirty = True
        self.plotter.render()

    def _on_render_start(self, *_):
        if self._dirty:
            self.refresh(self.interactive_scale if self._interacting else 1.0, render=False)

    def camera(self) -> Camera:
        """The clshade.Camera of the pyvista camera now (near and far fitted to the scene)."""
        cam = self.plotter.camera
        eye = np.array(cam.position, dtype=np.float64)
        at = np.array(cam.focal_point, dtype=np.float64)
        up = np.array(cam.up, dtype=np.float64)
        f = at - eye
        f = f / np.linalg.norm(f)
        depth = float(np.dot(self._centre - eye, f))
        r = max(self._radius, 1e-9) * 1.05
        far = max(depth + r, 1e-3)
        near = max(depth - r, far * 1e-4)
        if cam.parallel_projection:
            return Camera.orthographic(tuple(eye), tuple(at), tuple(up), height=2.0 * cam.parallel_scale,
                                       near=near, far=far)
        return Camera.look_at(tuple(eye), tuple(at), tuple(up), fov_y=cam.view_angle, near=near, far=far)

    def refresh(self, scale: float = 1.0, render: bool = True):
        """Render the scene through clshade for the current camera and show it; returns the Frame."""
        from vtkmodules.util.numpy_support import numpy_to_vtk
        from vtkmodules.vtkCommonDataModel import vtkImageData
        self._dirty = False
        w, h = self.plotter.window_size
        w, h = max(1, round(w * scale)), max(1, round(h * scale))
        scene = dataclasses.replace(self.scene, camera=self.camera())
        # while dragging, one sample per pixel: the interactive frames are for speed
        frame = self.renderer.render(scene, w, h, samples=self.samples if scale == 1.0 else 1, **self.options)
        rgb = frame.to_uint8()[::-1, :, :3]
        image = vtkImageData()
        image.SetDimensions(w, h, 1)
        arr = numpy_to_vtk(np.ascontiguousarray(rgb).reshape(-1, 3), deep=True)
        arr.SetName("rgb")
        image.GetPointData().SetScalars(arr)
        self._texture.SetInputData(image)
        self._texture.Modified()
        self.frames += 1
        self.last_frame = frame
        if render:
            self.plotter.render()
        return frame

    def screenshot(self, path=None) -> np.ndarray:
        """The window's pixels now, (H, W, 3) uint8 (and written to path as PNG if given)."""
        self.plotter.render()
        img = self.plotter.screenshot(None if path is None else str(path), return_img=True)
        return np.asarray(img)[..., :3].copy()

    def show(self, screenshot=None):
        """Open the window (blocks until closed) or, off-screen, take the screenshot; see show()."""
        return _finish(self.plotter, screenshot)

    def close(self) -> None:
        self.plotter.close()


def view(scene: Scene, renderer=None, **kwargs):
    """Open a :class:`Viewer` on scene and block until its window closes.

    kwargs go to Viewer; with off_screen=True (or screenshot=path) it renders
    one frame and returns the pixels instead."""
    screenshot = kwargs.pop("screenshot", None)
    if screenshot is not None and kwargs.get("off_screen") is None:
        kwargs["off_screen"] = True
    return Viewer(scene, renderer, **kwargs).show(screenshot)
