"""Every Python block of README.md runs as written, at small sizes, with only
bundled or generated meshes, in a scratch folder holding a copy of scenes/."""
from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest

import clshade

ROOT = Path(__file__).resolve().parents[1]
BLOCKS = re.findall(r"^```python\n(.*?)^```", (ROOT / "README.md").read_text(), flags=re.S | re.M)


def test_the_readme_has_python_blocks():
    assert len(BLOCKS) >= 4


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_readme_block_runs(index, tmp_path, monkeypatch, capsys):
    import pyvista as pv
    shutil.copytree(ROOT / "scenes", tmp_path / "scenes")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(pv, "OFF_SCREEN", True)           # windows drawn off screen (no display here)
    render = clshade.Renderer.render

    def small(self, scene, width, height, *args, **kwargs):
        # a tenth of the size the README asks for (at least 8x6): the code, not the pixels, is tested
        return render(self, scene, max(8, int(width) // 10), max(6, int(height) // 10), *args, **kwargs)
    monkeypatch.setattr(clshade.Renderer, "render", small)
    exec(compile(BLOCKS[index], f"README.md python block {index}", "exec"), {"__name__": "__readme__"})
