"""Every command that writes refuses an output it cannot write, before any work: one line, exit 2."""

from pathlib import Path

import pytest
import trimesh

from gpgrasp._io import check_writable
from gpgrasp.cli import main

PROC = Path("/proc")


def _unwritable(tmp_path: Path, case: str) -> Path:
    """A folder path whose parent cannot take it: under /proc (root may write anywhere else) or
    under a file."""
    if case == "proc":
        if not PROC.is_dir():
            pytest.skip("no /proc here")
        return PROC / "nope"
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder\n")
    return blocker / "nope"


def _commands(tmp_path: Path, out: Path) -> dict[str, list[str]]:
    meshes = tmp_path / "meshes"
    meshes.mkdir()
    trimesh.creation.box(extents=(0.05, 0.05, 0.1)).export(meshes / "box.stl")
    return {
        "run": ["run", "cylinder", "--quick", "--out", str(out)],
        "demo": ["demo", "--out", str(out)],
        "reproduce": ["reproduce", "--quick", "--out", str(out)],
        "batch": ["batch", str(meshes), "--out", str(out)],
        "model": ["model", "cylinder", "--out", str(out / "m.npz")],
        "plan": ["plan", "missing.npz", "--out", str(out / "g.json")],
        "train-ik": ["train-ik", "--hand", "barrett", "--out", str(out / "ik.npz")],
        "hand": ["hand", "barrett", "--sample", "5", "--out", str(out / "s.npz")],
        "simulate": ["simulate", "missing.json", "--object", "cylinder", "--animation", str(out / "a.html")],
    }


@pytest.mark.parametrize("case", ["proc", "under-a-file"])
@pytest.mark.parametrize(
    "name", ["run", "demo", "reproduce", "batch", "model", "plan", "train-ik", "hand", "simulate"]
)
def test_an_unwritable_output_is_one_line_exit_2_and_nothing_written(
    tmp_path, monkeypatch, capsys, name, case
):
    monkeypatch.chdir(tmp_path)
    out = _unwritable(tmp_path, case)
    argv = _commands(tmp_path, out)[name]
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("gpgrasp: error: cannot write")
    assert str(out) in err and any(w in err for w in ("not writable", "not a folder", "does not exist"))
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before  # nothing written


def test_check_writable_cases(tmp_path):
    (tmp_path / "f").write_text("x")
    assert check_writable(tmp_path / "new.json") == tmp_path / "new.json"
    assert check_writable(tmp_path / "new", folder=True) == tmp_path / "new"
    assert check_writable(tmp_path / "a" / "b" / "c", folder=True, parents=True) == tmp_path / "a" / "b" / "c"
    with pytest.raises(ValueError, match=r"folder .*a does not exist"):
        check_writable(tmp_path / "a" / "b", folder=True)
    with pytest.raises(ValueError, match="it is a folder"):
        check_writable(tmp_path, what="model")
    with pytest.raises(ValueError, match="a file of that name exists"):
        check_writable(tmp_path / "f", folder=True)
    with pytest.raises(ValueError, match=r"folder .*f is not a folder"):
        check_writable(tmp_path / "f" / "x", folder=True, parents=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f"]  # the probes left nothing
