"""Device choice and the messages for a missing platform or a failed build."""
import pyopencl as cl
import pytest

import clshade
from clshade import device as devmod
from clshade.programs import ProgramCache


def test_default_is_pocl_cpu(monkeypatch):
    monkeypatch.delenv("CLSHADE_DEVICE", raising=False)
    monkeypatch.delenv("PYOPENCL_CTX", raising=False)
    d = devmod.find_device()
    names = [x.platform.name for x in devmod.all_devices()]
    if any("Portable Computing Language" in n for n in names):
        assert "Portable Computing Language" in d.platform.name
        assert d.type & cl.device_type.CPU


def test_env_substring_selects_and_unknown_lists_devices(monkeypatch):
    first = devmod.all_devices()[0]
    monkeypatch.setenv("CLSHADE_DEVICE", first.name[:6])
    assert devmod.find_device().name == first.name
    monkeypatch.setenv("CLSHADE_DEVICE", "no-such-device-xyz")
    with pytest.raises(clshade.NoOpenCLError, match="no-such-device-xyz.*the devices here are"):
        devmod.find_device()


def test_explicit_argument_wins_over_env(monkeypatch):
    monkeypatch.setenv("CLSHADE_DEVICE", "no-such-device-xyz")
    d = devmod.all_devices()[0]
    assert clshade.Renderer(device=d).device == d


def test_no_platform_gives_instructions(monkeypatch):
    monkeypatch.setattr(devmod.cl, "get_platforms", lambda: [])
    with pytest.raises(clshade.NoOpenCLError, match="pocl-binary-distribution"):
        clshade.Renderer()


def test_kernel_build_failure_carries_log_and_file(tmp_path, monkeypatch, renderer):
    bad = tmp_path / "kernels"
    bad.mkdir()
    (bad / "lighting.h").write_text("/* empty */\n")
    (bad / "broken.cl").write_text("__kernel void k(__global float *x) { x[0] = undefined_symbol; }\n")
    monkeypatch.setattr("clshade.programs.kernel_dir", lambda: bad)
    cache = ProgramCache(renderer.context)
    with pytest.raises(clshade.KernelBuildError) as info:
        cache.kernels("broken.cl", ())
    text = str(info.value)
    assert "broken.cl" in text and "undefined_symbol" in text and "options:" in text


def test_devices_command_lists_the_default(capsys):
    from clshade.cli import main
    assert main(["devices"]) == 0
    out = capsys.readouterr().out
    assert "*" in out          # the default device is marked
