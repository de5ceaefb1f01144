"""The core install (no torch, no onnx): `import stride`, every command's --help, prediction,
and the commands that need the `train` extra say so in one line.

Each case runs in a fresh interpreter whose imports of torch and onnx fail, as on a machine
where only `pip install stride` was run.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from stride.cli import build_parser
from stride.io import read_bvh, sample_path

BLOCK = ("import sys\n"
         "class NoTorch:\n"
         "    def find_spec(self, name, path=None, target=None):\n"
         "        if name.split('.')[0] in ('torch', 'onnx'):\n"
         "            raise ModuleNotFoundError(f'No module named {name!r}', name=name)\n"
         "sys.meta_path.insert(0, NoTorch())\n")
"""Makes `import torch` / `import onnx` fail as if they were not installed."""


def run_without_torch(code: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", BLOCK + code], capture_output=True, text=True, cwd=cwd, timeout=600)


def stride_without_torch(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    code = f"from stride.cli import main\nsys.exit(main({list(args)!r}))"
    return run_without_torch(code, cwd)


def command_names() -> list[str]:
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    return sorted(sub.choices)


def test_import_and_every_help_without_torch():
    names = command_names()
    assert {"predict", "evaluate", "inspect", "relay", "replay", "bench", "train", "export", "prepare"} <= set(names)
    code = ("import stride, io, contextlib\n"
            "from stride.cli import main\n"
            f"for name in {names!r}:\n"
            "    out = io.StringIO()\n"
            "    with contextlib.redirect_stdout(out):\n"
            "        try:\n"
            "            main([name, '--help'])\n"
            "        except SystemExit as e:\n"
            "            assert e.code == 0, (name, e.code)\n"
            "    assert 'usage: stride ' + name in out.getvalue(), name\n"
            "assert 'torch' not in sys.modules\n"
            "print('ok', len(" + repr(names) + "))\n")
    r = run_without_torch(code)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == f"ok {len(names)}"


def test_predict_without_torch(tmp_path):
    r = stride_without_torch("predict", str(sample_path("bandai_walk")), "-o", str(tmp_path / "out"))
    assert r.returncode == 0, r.stderr
    for suffix in (".bvh", ".csv", ".png"):
        assert (tmp_path / "out" / f"bandai_walk{suffix}").stat().st_size > 0
    m = read_bvh(tmp_path / "out" / "bandai_walk.bvh")
    assert m.n_frames == read_bvh(sample_path("bandai_walk")).n_frames


@pytest.mark.parametrize("args", [
    ("train", "--cache", "nowhere", "--out", "runs/x"),
    ("export", "unet", "-o", "x.onnx"),
    ("predict", "SAMPLE", "-o", "out", "--backend", "torch"),
])
def test_torch_commands_say_which_extra(args, tmp_path):
    args = tuple(str(sample_path("bandai_walk")) if a == "SAMPLE" else a for a in args)
    r = stride_without_torch(*args, cwd=tmp_path)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert "pip install 'stride[train]'" in lines[0] and lines[0].startswith(f"stride {args[0]}: error: ")


def test_bench_without_torch_measures_onnx_and_names_the_extra():
    r = stride_without_torch("bench", "--repeats", "1")
    assert r.returncode == 0, r.stderr
    assert "streaming (1 core):" in r.stdout and "offline (" in r.stdout and "relay (1 core):" in r.stdout
    assert "eager PyTorch baseline skipped" in r.stdout and "stride[train]" in r.stdout


def test_output_into_a_closed_pipe_stops_without_a_traceback():
    """``stride inspect clip.bvh | head -3``: the reader goes away before stride has written; the
    command stops quietly with the shell's code for SIGPIPE, not a BrokenPipeError traceback."""
    code = f"import sys\nfrom stride.cli import main\nsys.exit(main(['inspect', {str(sample_path('bandai_walk'))!r}]))"
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    p.stdout.close()  # before the child has imported stride, let alone printed
    err = p.stderr.read()
    assert p.wait(timeout=600) == 141, err
    assert "Traceback" not in err and "BrokenPipeError" not in err, err
