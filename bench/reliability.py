"""Reliability counts: try to break clshade and count what held.

    python bench/reliability.py [--quick]

Prints four counts, each with what went wrong (0 is the answer):

- thread stress: frames and point sets computed by 4 threads sharing one
  Renderer (switch interval 0.1 ms), compared bit for bit with serial runs;
- inputs tried: bad arguments (colours, normals, directions, cameras,
  attenuation, sizes), each refused with a ValidationError or rendered finite;
- files fuzzed: crafted and random mesh files read in a child process,
  each refused with a ValidationError or read (a crash of the child counts);
- faults injected during a save: a full disk or Ctrl-C at each step of
  Frame.save and scenefile.save, after which the old file must be intact
  and no temporary file left.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import textwrap
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import clshade  # noqa: E402
from clshade import atomicio, scenefile, shapes  # noqa: E402
from clshade.errors import ValidationError  # noqa: E402


def _scene(lights, camera=None):
    camera = camera or clshade.Camera.look_at((0, 0, 4), (0, 0, 0), (0, 1, 0))
    return clshade.Scene([clshade.Object(shapes.sphere(1.0, 24, 12), clshade.Material(shininess=30))], lights, camera)


def thread_stress(renderer, rounds: int) -> tuple[int, int]:
    """(runs, runs that differ from the serial result)."""
    scenes = [_scene([clshade.PointLight((x, 2, 3)), clshade.PointLight((0, 1, 1.5), range=2 + x)])
              for x in (-1.0, 0.0, 1.0)]
    rng = np.random.default_rng(1)
    points = [(rng.normal(size=(n, 3)) - [0, 0, 3], rng.normal(size=(n, 3))) for n in (5, 64, 203)]
    light = [clshade.PointLight((1, 2, 3), attenuation=(1, 0.1, 0.01))]

    def job(k):
        kind, i, mode = k
        if kind == "points":
            return renderer.shade_points(*points[i], clshade.Material(), light, precision=mode)
        return renderer.render(scenes[i], 40, 30, shading=mode).color
    jobs = [("render", i, s) for i in range(3) for s in clshade.SHADINGS] + \
           [("points", i, p) for i in range(3) for p in ("float", "double")]
    want = {k: job(k) for k in jobs}
    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-4)
    try:
        with ThreadPoolExecutor(4) as pool:
            got = list(pool.map(job, jobs * rounds))
    finally:
        sys.setswitchinterval(old)
    return len(got), sum(not np.array_equal(g, want[k]) for k, g in zip(jobs * rounds, got))


def bad_inputs(renderer) -> tuple[int, int]:
    """(inputs tried, inputs that were neither refused nor rendered finite)."""
    p, n = [[0.0, 0.0, -1.0]], [[0.0, 0.0, 1.0]]
    tries = []
    for big in (1e13, 1e39, 1e300):
        tries += [lambda b=big: clshade.PointLight((1, 2, 3), diffuse=(b, 1, 1)),
                  lambda b=big: clshade.Material(diffuse=(b, 1, 1))]
    for scale in (1e39, 1e300, 1e-30, 1e-300, 5e-324):
        for precision in ("float", "fast", "double"):
            tries.append(lambda s=scale, pr=precision: renderer.shade_points(
                p, np.array(n) * s, clshade.Material(), [clshade.PointLight((2, 3, 4))], precision=pr))
    for direction in ((0, 1e308, 1e308), (0, 1e-308, 0), (0, 0, 0)):
        tries.append(lambda d=direction: clshade.SpotLight((0, 0, 0), d, 30))
    for kq in (1e20, 1e28, 1e30):
        for precision in ("float", "fast"):
            tries.append(lambda k=kq, pr=precision: renderer.shade_points(
                p, n, clshade.Material(), [clshade.PointLight((0, 0, 1e5), attenuation=(1, 0, k))], precision=pr))
    for near, far in ((1e-8, 1e9), (1.0, 1e16), (1e-3, 1e20), (0.1, 100.0)):
        cam = clshade.Camera.look_at((0, 0, 4), (0, 0, 0), (0, 1, 0), near=near, far=far)
        spot = clshade.SpotLight((0, 3, 0), (0, -1, 0), 30, ambient=(0, 0, 0))
        tries.append(lambda c=cam, s=spot: _same_as_uber(renderer, _scene([s], c)))
    tries.append(lambda: renderer.shade_points(np.zeros((0, 3)), np.zeros((0, 3)), clshade.Material(),
                                               [clshade.PointLight((2, 3, 4))]))
    for face_id in ([2 ** 40], [0.5], [-2]):
        tries.append(lambda f=face_id: renderer.interpolate_colors(f, [[1, 0, 0]], [[0, 1, 2]], np.ones((3, 4))))
    bad = 0
    for t in tries:
        try:
            out = t()
        except ValidationError:
            continue
        if isinstance(out, np.ndarray) and not np.all(np.isfinite(out)):
            bad += 1
        if out is False:
            bad += 1
    return len(tries), bad


def _same_as_uber(renderer, scene) -> bool:
    a = renderer.render(scene, 32, 24).color
    b = renderer.render(scene, 32, 24, specialize=False).color
    return bool(np.max(np.abs(a - b)) <= 1e-6)


_READER = """
import sys, clshade
for path in sys.argv[1:]:
    try:
        clshade.Mesh.read(path)
        print("read", path, flush=True)
    except clshade.ValidationError:
        print("refused", path, flush=True)
    except Exception as exc:
        print("other", path, type(exc).__name__, flush=True)
"""


def fuzz_files(folder: Path, count: int) -> tuple[int, int]:
    """(files fuzzed, files that crashed the reader or raised other than ValidationError)."""
    rng = np.random.default_rng(7)
    header = ("ply\nformat {fmt} 1.0\nelement vertex {n}\nproperty float x\nproperty float y\n"
              "property float z\nelement face {m}\nproperty list uchar int vertex_indices\nend_header\n")
    body = "0 0 0\n0 1 0\n1 0 0\n3 0 1 2\n"
    files = []
    counts = ["-5", "0", "3", "2147483647", "2147483648", "99999999999999999999", "1e3", "x"]
    for i in range(count):
        kind = i % 4
        path = folder / f"f{i}.{['ply', 'ply', 'stl', 'vtk'][kind]}"
        if kind == 0:
            path.write_text(header.format(fmt="ascii", n=rng.choice(counts), m=rng.choice(counts)) + body)
        elif kind == 1:
            path.write_bytes(header.format(fmt="binary_little_endian", n=rng.choice(counts), m=1).encode()
                             + rng.integers(0, 256, int(rng.integers(0, 200)), dtype=np.uint8).tobytes())
        elif kind == 2:
            path.write_bytes(b"\0" * 80 + int(rng.integers(0, 2 ** 32)).to_bytes(4, "little")
                             + rng.integers(0, 256, int(rng.integers(0, 500)), dtype=np.uint8).tobytes())
        else:
            path.write_bytes(rng.integers(0, 256, int(rng.integers(1, 3000)), dtype=np.uint8).tobytes())
        files.append(path)
    bad, pending = 0, [str(f) for f in files]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    while pending:           # a crash ends the child: count it, go on with the rest
        r = subprocess.run([sys.executable, "-c", textwrap.dedent(_READER), *pending], capture_output=True,
                           text=True, env=env, timeout=600)
        done = [line.split()[1] for line in r.stdout.splitlines() if line.split()[:1] != [""]]
        for line in r.stdout.splitlines():
            if line.startswith("other"):
                bad += 1
                if os.environ.get("RELIABILITY_VERBOSE"):
                    print(line, file=sys.stderr)
        pending = pending[len(done):]
        if r.returncode != 0 and pending:
            bad += 1
            if os.environ.get("RELIABILITY_VERBOSE"):
                print("crashed", r.returncode, pending[0], r.stderr[-300:], file=sys.stderr)
            pending = pending[1:]
    return len(files), bad


def save_faults(folder: Path) -> tuple[int, int]:
    """(faults injected, faults after which the old file was lost or a temporary left)."""
    sf = scenefile.loads(textwrap.dedent("""
        [camera]
        eye = [0, 0, 4]
        at = [0, 0, 0]
        [[objects]]
        mesh = "sphere"
        args = { theta = 12, phi = 6 }
    """))
    frame = clshade.Renderer().render(sf.scene, 16, 12)
    writers = {"png": lambda p: frame.save(p), "toml": lambda p: scenefile.save(sf, p)}
    steps = ("mkstemp", "fsync", "chmod", "replace")
    faults, bad = 0, 0
    real = {name: getattr(target, name) for target, name in ((atomicio.tempfile, "mkstemp"), (atomicio.os, "fsync"),
                                                               (atomicio.os, "chmod"), (atomicio.os, "replace"))}
    for ext, write in writers.items():
        for step in steps:
            for fault in (OSError(28, "No space left on device"), KeyboardInterrupt()):
                target = folder / f"old.{ext}"
                target.write_bytes(b"the old file")
                owner = atomicio.tempfile if step == "mkstemp" else atomicio.os

                def broken(*a, _f=fault, **k):
                    raise _f
                setattr(owner, step, broken)
                try:
                    write(target)
                except (OSError, KeyboardInterrupt):
                    pass
                finally:
                    setattr(owner, step, real[step])
                faults += 1
                left = [p.name for p in folder.iterdir() if p.name != target.name]
                if target.read_bytes() != b"the old file" or left:
                    bad += 1
                target.unlink()
    return faults, bad


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer thread rounds and fuzzed files")
    args = ap.parse_args(argv)
    renderer = clshade.Renderer()
    rows = [("thread stress runs", *thread_stress(renderer, 2 if args.quick else 10)),
            ("inputs tried", *bad_inputs(renderer))]
    with tempfile.TemporaryDirectory() as tmp:
        fuzz = Path(tmp) / "fuzz"
        fuzz.mkdir()
        rows.append(("files fuzzed", *fuzz_files(fuzz, 40 if args.quick else 200)))
        saves = Path(tmp) / "saves"
        saves.mkdir()
        rows.append(("faults injected during a save", *save_faults(saves)))
    print(f"{'what':<32}{'count':>8}{'went wrong':>12}")
    for name, total, wrong in rows:
        print(f"{name:<32}{total:>8}{wrong:>12}")
    return 0 if all(wrong == 0 for _, _, wrong in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
