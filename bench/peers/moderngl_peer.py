"""The OpenGL peer: moderngl on a standalone EGL context (Mesa's llvmpipe on a
machine without a GPU), drawing the same mesh with the same per-fragment
Blinn-Phong as clshade's Phong frames and reading back float RGBA.

Set up as a moderngl user would for speed:
- one vertex buffer (position + normal interleaved, float32) and one index
  buffer, in one vertex array built once; the program built once, with the
  light count a compile-time constant (the loop unrolls, as clshade's
  specialised kernels do);
- an RGBA32F colour attachment and a 24-bit depth attachment, no MSAA, depth
  test on; back-face culling on for a closed, consistently oriented mesh
  (clshade skips those faces too: they are hidden), off otherwise;
- readback into a preallocated float32 array (Framebuffer.read_into);
- warm-up frames first (shader compilation, llvmpipe's JIT of the draw
  state); then each timed frame is clear + draw + read_into + ctx.finish().

The lighting is clshade's model (kernels/lighting.h, clshade/reference.py)
for point and directional lights: ambient sum(ka Ia) + per light
att * (kd Id max(L.N, 0) + ks Is (N.H)^shininess), the specular gated by
L.N > 0, attenuation 1 / max(kc + kl d + kq d^2, 1e-6) for w = 1 lights, all
in eye space; unclamped colours; alpha = the material's diffuse alpha.
Spotlights and range-limited lights are not drawn by this peer
(UnsupportedScene)."""
from __future__ import annotations

import numpy as np

MAX_LIGHTS = 64

VERTEX_SHADER = """
#version 330
uniform mat4 model_view;
uniform mat4 projection;
uniform mat3 normal_matrix;
in vec3 in_position;
in vec3 in_normal;
out vec3 eye_position;
out vec3 eye_normal;
void main() {
    vec4 p = model_view * vec4(in_position, 1.0);
    eye_position = p.xyz;
    eye_normal = normal_matrix * in_normal;
    gl_Position = projection * p;
}
"""

FRAGMENT_SHADER = """
#version 330
#define N_LIGHTS %(n_lights)d
uniform vec4 light_position[N_LIGHTS];     // eye space; w = 0: directional
uniform vec3 light_attenuation[N_LIGHTS];  // kc, kl, kq
uniform vec3 diffuse_product[N_LIGHTS];    // kd * Id
uniform vec3 specular_product[N_LIGHTS];   // ks * Is
uniform vec3 ambient_sum;                  // ka * sum of Ia
uniform float shininess;
uniform float alpha;
in vec3 eye_position;
in vec3 eye_normal;
out vec4 color;
void main() {
    float n_len = length(eye_normal);
    vec3 rgb = ambient_sum;
    if (n_len > 0.0) {                      // a zero normal lights as ambient only
        vec3 N = eye_normal / n_len;
        vec3 E = length(eye_position) > 0.0 ? normalize(-eye_position) : N;
        for (int k = 0; k < N_LIGHTS; ++k) {
            vec4 lp = light_position[k];
            vec3 to_light = lp.xyz - eye_position * lp.w;
            float d = length(to_light);
            vec3 L = d > 0.0 ? to_light / d : N;
            float att = 1.0;
            if (lp.w != 0.0) {
                vec3 a = light_attenuation[k];
                att = 1.0 / max(a.x + d * a.y + d * d * a.z, 1e-6);
            }
            float ldotn = dot(L, N);
            vec3 h = L + E;
            float spec = 0.0;
            if (ldotn > 0.0 && max(abs(h.x), max(abs(h.y), abs(h.z))) > 1e-6) {
                float ndoth = clamp(dot(N, normalize(h)), 0.0, 1.0);
                spec = shininess == 0.0 ? 1.0 : (ndoth > 0.0 ? pow(ndoth, shininess) : 0.0);
            }
            rgb += att * (clamp(ldotn, 0.0, 1.0) * diffuse_product[k] + spec * specular_product[k]);
        }
    }
    color = vec4(rgb, alpha);
}
"""


class Unavailable(RuntimeError):
    """moderngl or an EGL context cannot be had on this machine."""


class UnsupportedScene(ValueError):
    """A scene this peer does not draw (several objects, spotlights, ranges)."""


def create_context():
    """A standalone moderngl context on EGL (no window, no display)."""
    try:
        import moderngl
    except ImportError as exc:
        raise Unavailable(f"moderngl is not installed ({exc}); pip install moderngl") from None
    try:
        return moderngl.create_standalone_context(backend="egl")
    except Exception as exc:
        raise Unavailable(f"no standalone EGL context: {type(exc).__name__}: {exc}") from None


def gl_info(ctx) -> dict:
    """The driver's own strings: GL_RENDERER (llvmpipe and its LLVM), GL_VERSION
    (which carries Mesa's version), GL_VENDOR, and moderngl's version."""
    import moderngl
    info = ctx.info
    return {"gl_renderer": info.get("GL_RENDERER"), "gl_version": info.get("GL_VERSION"),
            "gl_vendor": info.get("GL_VENDOR"), "moderngl": moderngl.__version__,
            "mesa_version": _mesa_version(info.get("GL_VERSION") or "")}


def _mesa_version(gl_version: str):
    parts = gl_version.split("Mesa", 1)
    return parts[1].strip().split()[0] if len(parts) == 2 and parts[1].strip() else None


def _scene_arrays(scene):
    """Vertex data, indices and uniforms of a one-object scene, from the same
    matrices and lights clshade uses (clshade.Camera.view, projection_matrix,
    the object's model matrix, lights moved to eye space)."""
    from clshade.scene import SpotLight
    if len(scene.objects) != 1:
        raise UnsupportedScene("the moderngl peer draws one object")
    obj = scene.objects[0]
    if len(scene.lights) > MAX_LIGHTS:
        raise UnsupportedScene(f"at most {MAX_LIGHTS} lights")
    for light in scene.lights:
        if isinstance(light, SpotLight) and light.cutoff != 180.0:
            raise UnsupportedScene("spotlights are not drawn by the moderngl peer")
        if light.range is not None:
            raise UnsupportedScene("range-limited lights are not drawn by the moderngl peer")
    mesh, mat = obj.mesh, obj.material
    model_view = scene.camera.view @ obj.model
    normal_matrix = np.linalg.inv(model_view[:3, :3]).T
    vertices = np.hstack([mesh.vertices, mesh.vertex_normals]).astype("f4")
    indices = np.ascontiguousarray(mesh.faces, dtype="i4")
    view = scene.camera.view
    n = max(len(scene.lights), 1)
    uniforms = {"light_position": np.zeros((n, 4)), "light_attenuation": np.zeros((n, 3)),
                "diffuse_product": np.zeros((n, 3)), "specular_product": np.zeros((n, 3))}
    uniforms["light_attenuation"][:, 0] = 1.0
    ambient = np.zeros(3)
    for k, light in enumerate(scene.lights):
        uniforms["light_position"][k] = view @ np.asarray(light.position, float)
        uniforms["light_attenuation"][k] = light.attenuation
        uniforms["diffuse_product"][k] = np.multiply(mat.diffuse[:3], light.diffuse[:3])
        uniforms["specular_product"][k] = np.multiply(mat.specular[:3], light.specular[:3])
        ambient += np.multiply(mat.ambient[:3], light.ambient[:3])
    uniforms.update(ambient_sum=ambient, shininess=float(mat.shininess), alpha=float(mat.diffuse[3]),
                    model_view=model_view, normal_matrix=normal_matrix)
    front = front_winding(mesh, model_view)
    return vertices, indices, uniforms, n, front


def front_winding(mesh, model_view):
    """'ccw' or 'cw': the winding of the outward faces on screen, where
    back-face culling is exact (a closed mesh, every face wound the same way
    relative to its outside: clshade's own test, Mesh.outward_signs); None
    where it is not (then nothing is culled)."""
    try:
        signs = mesh.outward_signs
    except Exception:            # no such property in this clshade: do not cull
        return None
    if signs is None or len(np.unique(signs)) != 1:
        return None
    outward_ccw = int(np.asarray(signs)[0]) > 0
    if np.linalg.det(model_view[:3, :3]) < 0:      # a mirroring model-view turns windings over
        outward_ccw = not outward_ccw
    return "ccw" if outward_ccw else "cw"


def _gl_matrix(m) -> tuple:
    """A numpy row-major matrix as GLSL's column-major uniform values."""
    return tuple(np.asarray(m, "f4").T.ravel())


class PhongFrames:
    """One scene, drawn repeatedly: frame() returns (H, W, 4) float32 RGBA with
    row 0 at the top (a flipped view of the read-back buffer: no copy)."""

    def __init__(self, scene, width: int, height: int, cull_back_faces: bool | None = None, ctx=None):
        import moderngl
        vertices, indices, uniforms, n_lights, front = _scene_arrays(scene)
        self.ctx = ctx or create_context()
        self.width, self.height = width, height
        if cull_back_faces and front is None:
            raise UnsupportedScene("back-face culling asked for a mesh that is not closed and oriented")
        self.cull = front is not None if cull_back_faces is None else bool(cull_back_faces)
        self.front_face = front or "ccw"
        self.program = self.ctx.program(vertex_shader=VERTEX_SHADER,
                                        fragment_shader=FRAGMENT_SHADER % {"n_lights": n_lights})
        for name, value in uniforms.items():
            if name not in self.program:       # unused (e.g. attenuation of directional lights only)
                continue
            if name in ("model_view", "normal_matrix"):
                self.program[name].value = _gl_matrix(value)
            elif isinstance(value, np.ndarray):
                self.program[name].write(np.asarray(value, "f4").tobytes())
            else:
                self.program[name].value = value
        self.program["projection"].value = _gl_matrix(scene.camera.projection_matrix(width / height))
        self.vbo = self.ctx.buffer(vertices.tobytes())
        self.ibo = self.ctx.buffer(indices.tobytes())
        self.vao = self.ctx.vertex_array(self.program, [(self.vbo, "3f 3f", "in_position", "in_normal")],
                                         index_buffer=self.ibo, index_element_size=4)
        self.fbo = self.ctx.framebuffer(color_attachments=[self.ctx.renderbuffer((width, height), 4, dtype="f4")],
                                        depth_attachment=self.ctx.depth_renderbuffer((width, height)))
        self.background = tuple(float(c) for c in scene.background)
        self.pixels = np.empty((height, width, 4), np.float32)
        self.flags = moderngl.DEPTH_TEST | (moderngl.CULL_FACE if self.cull else 0)
        self.n_triangles = int(indices.shape[0])

    def frame(self) -> np.ndarray:
        ctx = self.ctx
        self.fbo.use()
        ctx.viewport = (0, 0, self.width, self.height)
        ctx.enable_only(self.flags)
        ctx.front_face = self.front_face
        self.fbo.clear(*self.background, depth=1.0)
        self.vao.render(mode=ctx.TRIANGLES)
        self.fbo.read_into(self.pixels, components=4, dtype="f4")
        ctx.finish()
        return self.pixels[::-1]

    def release(self) -> None:
        for obj in (self.vao, self.vbo, self.ibo, self.fbo, self.program):
            obj.release()
