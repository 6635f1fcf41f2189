"""A frame as stages: its settings, its timings, its buffers, its rasterizer."""
from __future__ import annotations

import numpy as np
import pyopencl as cl
import pytest

import clshade
from clshade import cli, frame as frame_module
from clshade.target import Target

from conftest import simple_scene


def test_every_stage_records_its_time(renderer):
    for shading in clshade.SHADINGS:
        frame = renderer.render(simple_scene(), 24, 16, shading=shading)
        assert tuple(frame.timings) == frame_module.TIMINGS
        stages = sum(frame.timings[s] for s in frame_module.STAGES)
        assert all(frame.timings[s] >= 0 for s in frame_module.TIMINGS)
        assert stages <= frame.timings["total"]
        assert frame.timings["kernel"] > 0


def test_the_command_line_tables_every_timing():
    assert set(cli.STAGES) == set(frame_module.TIMINGS)


@pytest.mark.parametrize("shading", ["flat", "gouraud"])
def test_what_one_kernel_writes_and_the_next_reads_is_read_write(renderer, monkeypatch, shading):
    # the per-point colours: written by shade_vertices, read by the resolve
    seen = {}
    enqueue = renderer.enqueue

    def spy(kernel, n, args, events=None):
        seen[kernel.function_name] = args
        return enqueue(kernel, n, args, events)
    monkeypatch.setattr(renderer, "enqueue", spy)
    renderer.render(simple_scene(), 24, 16, shading=shading)
    colors = seen["shade_vertices"]["color"]
    resolve = seen["gouraud_resolve" if shading == "gouraud" else "flat_resolve"]
    assert resolve["vertex_color" if shading == "gouraud" else "face_color"] is colors
    assert colors.flags & cl.mem_flags.READ_WRITE


def test_the_rasterizer_is_a_setting(renderer):
    frame = renderer.render(simple_scene(), 24, 16, rasterizer="numpy")
    assert frame.rasterizer == "numpy" == frame.plan.rasterizer
    assert "rasterizer: numpy" in frame.plan.explain()
    assert renderer.render(simple_scene(), 24, 16).rasterizer == renderer.rasterizer
    with pytest.raises(clshade.ValidationError, match="rasterizer: expected one of 'numba', 'numpy'"):
        renderer.render(simple_scene(), 24, 16, rasterizer="vulkan")
    with pytest.raises(clshade.ValidationError, match="rasterizer"):
        clshade.Renderer(renderer.device, rasterizer="vulkan")
    with pytest.raises(clshade.ValidationError, match="rasterizer"):
        renderer.plan(simple_scene(), rasterizer="vulkan")


def test_both_rasterizers_through_the_public_switch_give_the_same_frame(renderer):
    assert clshade.Renderer(renderer.device).rasterizer == "numba"      # the default
    frames = {name: renderer.render(simple_scene(), 24, 16, rasterizer=name) for name in ("numba", "numpy")}
    assert [f.rasterizer for f in frames.values()] == ["numba", "numpy"]
    assert np.array_equal(frames["numba"].color, frames["numpy"].color)
    assert np.array_equal(frames["numba"].gbuffer.face_id, frames["numpy"].gbuffer.face_id)


def test_the_switches_that_replace_private_hooks_are_checked(renderer):
    with pytest.raises(clshade.ValidationError, match="zero_copy"):
        clshade.Renderer(renderer.device, zero_copy="yes")
    with pytest.raises(clshade.ValidationError, match="vector_width"):
        clshade.Renderer(renderer.device, vector_width=4)
    scalar = clshade.Renderer(renderer.device, vector_width=1)
    assert scalar.vector_width(1 << 20, "float") == 1
    # the width Target.for_device chose for the device
    assert renderer.vector_width(1 << 20, "float") == Target.for_device(renderer.device).points_per_item


SCENE = """
[image]
width = 32
height = 24
[camera]
eye = [0, 0, 4]
at = [0, 0, 0]
[[objects]]
mesh = "sphere"
args = { theta = 12, phi = 6 }
[[lights]]
type = "spot"
position = [0, 3, 2]
direction = [0, -1, -0.5]
cutoff = 180
"""


def test_the_command_line_takes_the_rasterizer_and_counts_light_kinds_as_the_plan(tmp_path, capsys):
    scene = tmp_path / "scene.toml"
    scene.write_text(SCENE)
    assert cli.main(["render", str(scene), "-o", str(tmp_path / "a.png"), "--rasterizer", "numpy",
                     "--explain"]) == 0
    out = capsys.readouterr().out
    assert "1 point, 0 directional, 0 spot" in out           # a cutoff-180 SpotLight has no cone
    assert "spot: off" in out and "rasterizer numpy" in out
    with pytest.raises(SystemExit) as exc:
        cli.main(["render", str(scene), "-o", str(tmp_path / "b.png"), "--rasterizer", "opengl"])
    assert exc.value.code == 2


def test_a_renderer_shared_by_threads_gives_each_frame_its_own_image(renderer):
    from concurrent.futures import ThreadPoolExecutor
    scenes = [simple_scene(lights=[clshade.PointLight((x, 2.0, 3.0))]) for x in (-2.0, 0.0, 2.0)]
    want = {(i, s): renderer.render(scene, 40, 30, shading=s).color
            for i, scene in enumerate(scenes) for s in clshade.SHADINGS}
    jobs = list(want) * 3
    with ThreadPoolExecutor(4) as pool:
        got = list(pool.map(lambda job: renderer.render(scenes[job[0]], 40, 30, shading=job[1]).color, jobs))
    assert all(np.array_equal(g, want[job]) for g, job in zip(got, jobs))
