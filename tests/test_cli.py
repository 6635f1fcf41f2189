"""The command line, run as a subprocess: success cases write what they say, bad input
exits non-zero with one line on stderr."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from clshade import cli

SCENE = """
[image]
width = 64
height = 48
background = [0.1, 0.1, 0.2]
[camera]
eye = [0, 0, 4]
at = [0, 0, 0]
[[objects]]
mesh = "sphere"
args = { theta = 16, phi = 8 }
material = { diffuse = [0.8, 0.3, 0.1] }
[[lights]]
type = "point"
position = [2, 3, 4]
"""


def run(*args, cwd=None):
    env = dict(os.environ, COLUMNS="120")
    return subprocess.run([sys.executable, "-m", "clshade.cli", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd, env=env, timeout=120)


@pytest.fixture
def scene_file(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text(SCENE)
    return path


def test_help_lists_the_commands():
    result = run("--help")
    assert result.returncode == 0
    for command in ("render", "compare", "view", "devices", "bench"):
        assert command in result.stdout
    for command in ("render", "compare", "view", "bench"):
        with pytest.raises(SystemExit) as exc:
            cli.main([command, "--help"])
        assert exc.value.code == 0


def test_render_writes_the_png(scene_file, tmp_path):
    out = tmp_path / "out" / "toon.png"
    result = run("render", scene_file, "-o", out, "--shading", "toon", "--size", "40x30", "--explain")
    assert result.returncode == 0, result.stderr
    img = np.asarray(Image.open(out))
    assert img.shape == (30, 40, 4)
    assert np.all(img[0, 0, :3] == (89, 89, 124))          # the background (0.1, 0.1, 0.2), sRGB-encoded
    assert "wrote" in result.stdout and "-DTOON" in result.stdout and "toon" in result.stdout
    assert "1 point" in result.stdout


def test_compare_writes_every_mode_the_error_map_and_timings(scene_file, tmp_path):
    out = tmp_path / "cmp"
    result = run("compare", scene_file, "-o", out)
    assert result.returncode == 0, result.stderr
    for name in ("flat", "gouraud", "phong", "toon", "gouraud_minus_phong", "compare"):
        assert (out / f"{name}.png").is_file(), name
    assert Image.open(out / "compare.png").size == (5 * 64, 48)
    summary = json.loads((out / "timings.json").read_text())
    assert set(summary["timings_s"]) == {"flat", "gouraud", "phong", "toon"}
    assert summary["gouraud_minus_phong"]["max"] > 0
    for mode in ("flat", "gouraud", "phong", "toon", "raster", "kernel"):
        assert mode in result.stdout


def test_view_screenshot_and_devices(scene_file, tmp_path):
    shot = tmp_path / "view.png"
    result = run("view", scene_file, "--screenshot", shot, "--size", "48x32")
    assert result.returncode == 0, result.stderr
    assert Image.open(shot).size == (48, 32)
    result = run("devices")
    assert result.returncode == 0, result.stderr
    assert "*" in result.stdout and "CLSHADE_DEVICE" in result.stdout


def test_bench_runs_the_source_tree_benchmark(tmp_path, monkeypatch, capsys):
    (tmp_path / "bench").mkdir()
    (tmp_path / "bench" / "__init__.py").write_text("")
    (tmp_path / "bench" / "run.py").write_text("import sys\nprint('bench args', sys.argv[1:])\nsys.exit(3)\n")
    result = run("bench", "--quick", cwd=tmp_path)
    assert result.returncode == 3 and "bench args ['--quick']" in result.stdout
    monkeypatch.setattr(cli, "_bench_root", lambda: None)
    assert cli.main(["bench"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("clshade: error: the benchmark is not available") and "\n" not in err


BAD = [
    (["render", "{missing}", "-o", "x.png"], "no such scene file"),
    (["render", "{bad_key}", "-o", "x.png"], "objects[0].colour: unknown key"),
    (["render", "{scene}", "-o", "x.png", "--size", "64by48"], "expected WIDTHxHEIGHT"),
    (["render", "{scene}", "-o", "x.png", "--shading", "wire"], "invalid choice: 'wire'"),
    (["render", "{scene}"], "-o/--output"),
    (["compare", "{scene}", "-o", "d", "--device", "no-such-device-xyz"], "no OpenCL device or platform name contains"),
    (["view", "{bad_toml}"], "invalid TOML"),
    (["frobnicate"], "invalid choice: 'frobnicate'"),
]


@pytest.mark.parametrize("args, message", BAD, ids=[m for _, m in BAD])
def test_bad_input_gives_one_line_and_non_zero(args, message, scene_file, tmp_path):
    (tmp_path / "bad_key.toml").write_text(SCENE.replace('mesh = "sphere"', 'mesh = "sphere"\ncolour = 1'))
    (tmp_path / "bad_toml.toml").write_text("[camera\n")
    names = {"missing": tmp_path / "nope.toml", "bad_key": tmp_path / "bad_key.toml",
             "bad_toml": tmp_path / "bad_toml.toml", "scene": scene_file}
    result = run(*(a.format(**names) for a in args), cwd=tmp_path)
    assert result.returncode != 0
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "error:" in lines[0] and message in lines[0]
    assert not (tmp_path / "x.png").exists()


def test_console_script_is_installed():
    script = Path(sys.executable).with_name("clshade")
    if not script.exists():
        pytest.skip("clshade is not installed as a console script in this environment")
    result = subprocess.run([str(script), "--version"], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and result.stdout.startswith("clshade ")
