"""A user's files are never at risk: every command writes only what it made, refuses anything else
with exit 2 and one line naming the path, and a crash at any moment leaves the old tree or the new.
"""
import json
import os
import random
import signal
import stat
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from derive import output
from tests.conftest import GENERATED, ROOT, SKEWED, run_cli


def _snapshot(folder: Path) -> dict:
    """Every path under ``folder`` (hidden ones too) with its bytes or None for a folder."""
    return {p.relative_to(folder).as_posix(): (p.read_bytes() if p.is_file() else None)
            for p in sorted(folder.rglob("*"))}


def _refused(res, *words):
    assert res.returncode == 2, res.stdout + res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: --") and "Traceback" not in res.stderr, res.stderr
    for w in words:
        assert w in lines[0], lines[0]


@pytest.fixture(scope="module")
def hp1_tree(tmp_path_factory):
    """One regeneration of the default geometry without figures (the folder a later run may replace)."""
    out = tmp_path_factory.mktemp("hp1") / "out"
    res = run_cli("regenerate", "--out", out, "--no-figures")
    assert res.returncode == 0, res.stderr
    return _snapshot(out)


def _ours(tmp_path, hp1_tree, name="out"):
    out = tmp_path / name
    for rel, data in hp1_tree.items():
        if data is None:
            (out / rel).mkdir(parents=True, exist_ok=True)
        else:
            (out / rel).parent.mkdir(parents=True, exist_ok=True)
            (out / rel).write_bytes(data)
    return out


def test_out_dot_in_a_clone_refuses_and_keeps_git_and_uncommitted_work(tmp_path):
    clone = tmp_path / "clone"
    subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
    (clone / "my_notes.txt").write_text("uncommitted work\n")
    (clone / "README.md").write_text("edited\n")
    before = _snapshot(clone)
    # -P: this working tree's derive, not the clone's (which is the last commit's)
    res = subprocess.run([sys.executable, "-P", "-m", "derive", "regenerate", "--out", "."], cwd=clone,
                         capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    _refused(res, ".git")
    assert _snapshot(clone) == before
    assert subprocess.run(["git", "-C", str(clone), "fsck", "--no-progress"], capture_output=True).returncode == 0


@pytest.mark.parametrize("case", ["user folder", "file", "below a file", "repository", "geometry's folder",
                                  "geometry's grandparent", "the package", "symlink"])
def test_refused_paths_change_nothing(tmp_path, case):
    geo = SKEWED
    if case == "user folder":
        out = tmp_path / "mine"
        (out / "src").mkdir(parents=True)
        (out / "notes.txt").write_text("mine")
        (out / "src" / "main.c").write_text("int main(void) { return 0; }\n")
        words = ("not empty", "not made by this generator")
    elif case == "file":
        out = tmp_path / "robot.txt"
        out.write_text("mine")
        words = ("is a file",)
    elif case == "below a file":
        (tmp_path / "robot.txt").write_text("mine")
        out = tmp_path / "robot.txt" / "sub"
        words = ("lies below", "which is a file")
    elif case == "repository":
        out = tmp_path / "repo"
        (out / ".git").mkdir(parents=True)
        words = (".git",)
    elif case in ("geometry's folder", "geometry's grandparent"):
        (tmp_path / "robots" / "mine").mkdir(parents=True)
        geo = tmp_path / "robots" / "mine" / "robot.toml"
        geo.write_bytes(SKEWED.read_bytes())
        out = geo.parent if case == "geometry's folder" else tmp_path / "robots"
        words = ("holds the geometry file",)
    elif case == "the package":
        out = ROOT / "derive"
        words = ("holds the derive package",)
    else:
        (tmp_path / "real").mkdir()
        out = tmp_path / "link"
        out.symlink_to(tmp_path / "real")
        words = ("symbolic link",)
    watch = ROOT / "derive" if case == "the package" else tmp_path
    before = _snapshot(watch)
    res = run_cli("regenerate", "--geometry", geo, "--out", out, "--no-figures")
    _refused(res, str(out), *words)
    assert _snapshot(watch) == before


def test_root_and_home_are_refused(tmp_path):
    res = run_cli("regenerate", "--out", "/", "--no-figures")
    _refused(res, "root folder")
    home = tmp_path / "home"
    home.mkdir()
    res = run_cli("regenerate", "--out", home, "--no-figures", env={**os.environ, "HOME": str(home)})
    _refused(res, "home folder")
    assert list(home.iterdir()) == []


def test_a_folder_of_ours_with_a_foreign_file_is_refused(tmp_path, hp1_tree):
    out = _ours(tmp_path, hp1_tree)
    (out / "c" / "my_main.c").write_text("int main(void) { return 0; }\n")
    before = _snapshot(tmp_path)
    res = run_cli("regenerate", "--out", out, "--no-figures")
    _refused(res, "c/my_main.c", "did not make")
    assert _snapshot(tmp_path) == before


def test_new_empty_and_own_folders_are_written(tmp_path, hp1_tree):
    own = _ours(tmp_path, hp1_tree, "own")
    (own / "python" / "__pycache__").mkdir()
    (own / "python" / "__pycache__" / "tricept.cpython-311.pyc").write_bytes(b"cache")
    (tmp_path / "empty").mkdir()
    res = run_cli("regenerate", "--out", own, "--no-figures")
    assert res.returncode == 0, res.stderr
    assert _snapshot(own) == hp1_tree
    files = {k: v for k, v in hp1_tree.items() if v is not None}
    for out in (tmp_path / "new" / "deeper", tmp_path / "empty"):
        output.write_tree(files, out)
        assert _snapshot(out) == hp1_tree
    assert json.loads((own / "manifest.json").read_text())["made_by"] == output.MARKER
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty", "new", "own"]   # nothing left beside


def test_default_out_is_generated_only_for_the_default_geometry(tmp_path):
    """Any other geometry goes to build/<file stem>/: a calibrated copy of a geometry keeps its
    name (the C prefix) but not its folder, and the command says where it wrote."""
    from derive.commands.common import default_out

    (tmp_path / "skewed_calibrated.toml").write_bytes(SKEWED.read_bytes())           # name = "skewed"
    res = subprocess.run([sys.executable, "-P", "-m", "derive", "regenerate", "--geometry", "skewed_calibrated.toml",
                          "--no-figures"],
                         cwd=tmp_path, capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert res.returncode == 0, res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["build", "skewed_calibrated.toml"]
    assert sorted(p.name for p in (tmp_path / "build").iterdir()) == ["skewed_calibrated"]
    assert (tmp_path / "build" / "skewed_calibrated" / "c" / "skewed.c").is_file()
    assert f" to {Path('build') / 'skewed_calibrated'}/ " in res.stdout and len(res.stdout.splitlines()) == 1
    wrists = [ROOT / "derive" / "geometries" / f"tricept_hp1_{w}.toml" for w in ("wrist", "ac_head")]
    assert [default_out(w) for w in wrists] == [Path("build/tricept_hp1_wrist"), Path("build/tricept_hp1_ac_head")]
    assert default_out(ROOT / "derive" / "geometries" / "tricept_hp1.toml") == Path("generated")
    make = subprocess.run(["make", "-n", "regenerate", f"GEOMETRY={SKEWED}"], cwd=ROOT, capture_output=True, text=True)
    line = next(li for li in make.stdout.splitlines() if "derive regenerate" in li)
    assert "--out" not in line                    # the CLI's default: build/skewed
    make = subprocess.run(["make", "-n", "regenerate", "OUT=generated"], cwd=ROOT, capture_output=True, text=True)
    assert "--out generated" in make.stdout
    assert "build/<file stem>/" in subprocess.run(["make", "help"], cwd=ROOT, capture_output=True, text=True).stdout


@pytest.mark.parametrize("mask", [0o022, 0o027])
def test_outputs_get_the_users_umask(tmp_path, hp1_tree, mask):
    out = tmp_path / "out"
    previous = os.umask(mask)
    try:
        output.write_tree({k: v for k, v in hp1_tree.items() if v is not None}, out)
        output.write_file(tmp_path / "one.csv", "t\n", "--csv", lambda data: True)
    finally:
        os.umask(previous)
    for p in [out, *out.rglob("*"), tmp_path / "one.csv"]:
        mode = stat.S_IMODE(p.stat().st_mode)
        assert mode == ((0o777 if p.is_dir() else 0o666) & ~mask), (p, oct(mode))


# --- crashes ---------------------------------------------------------------------------------------

_KILLER = textwrap.dedent("""
    import os, shutil, signal, sys
    from pathlib import Path
    from derive import output

    files, out, at = eval(Path(sys.argv[1]).read_text()), Path(sys.argv[2]), sys.argv[3]
    die = lambda: os.kill(os.getpid(), signal.SIGKILL)
    if at.startswith("write"):
        n, real = [int(at[5:])], Path.write_bytes
        def write_bytes(self, data):
            n[0] -= 1
            if n[0] < 0:
                die()
            return real(self, data)
        Path.write_bytes = write_bytes
    elif at == "before swap":
        real_x = output._exchange
        output._exchange = lambda a, b: die()
    elif at == "after swap":
        real_x = output._exchange
        output._exchange = lambda a, b: (real_x(a, b), die())
    elif at == "while removing the old tree":
        real_rm = shutil.rmtree
        def rmtree(path, *a, **kw):
            for p in sorted(Path(path).rglob("*"))[:3]:
                if p.is_file():
                    p.unlink()
            die()
        output.shutil.rmtree = rmtree
    output.write_tree(files, out)
""")


@pytest.fixture(scope="module")
def two_trees(hp1_generated, tmp_path_factory):
    """The files of two regenerations (the skewed robot's, then the HP1's) and where they are kept."""
    from derive import geometry, pipeline

    skewed = pipeline.generate(geometry.load(SKEWED)).files
    folder = tmp_path_factory.mktemp("trees")
    old, new = folder / "old.py", folder / "new.py"
    old.write_text(repr({k: output.as_bytes(v) for k, v in skewed.items()}))
    new.write_text(repr({k: output.as_bytes(v) for k, v in hp1_generated.files.items()}))
    return {"old": (old, {k: output.as_bytes(v) for k, v in skewed.items()}),
            "new": (new, {k: output.as_bytes(v) for k, v in hp1_generated.files.items()})}


def _kill_points(n_files):
    return [f"write{k}" for k in (0, 1, n_files // 2, n_files - 1)] + \
        ["before swap", "after swap", "while removing the old tree"]


def test_sigkill_at_every_stage_leaves_the_old_or_the_new_tree(tmp_path, two_trees):
    (_, old), (new_file, new) = two_trees["old"], two_trees["new"]
    for at in _kill_points(len(new)):
        out = tmp_path / at.replace(" ", "_") / "out"
        output.write_tree(old, out)
        res = subprocess.run([sys.executable, "-c", _KILLER, str(new_file), str(out), at], cwd=ROOT)
        assert res.returncode == -signal.SIGKILL, at
        assert output.read_tree(out) in (old, new), at
        # the next run finishes the job and leaves nothing of the crash beside the folder
        output.write_tree(new, out)
        assert output.read_tree(out) == new
        assert [p.name for p in out.parent.iterdir()] == ["out"], at


@pytest.mark.thorough
def test_sigkill_at_random_moments_of_a_real_regenerate(tmp_path, hp1_tree, two_trees):
    """The command itself, killed at random moments late in its run (where it writes)."""
    out = tmp_path / "out"
    old = two_trees["old"][1]
    rng = random.Random(5)
    t0 = time.perf_counter()
    assert run_cli("regenerate", "--out", out, "--no-figures").returncode == 0
    span = time.perf_counter() - t0
    new = output.read_tree(out)
    for _ in range(3):
        output.write_tree(old, out)
        proc = subprocess.Popen([sys.executable, "-m", "derive", "regenerate", "--out", str(out), "--no-figures"],
                                cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(rng.uniform(0.7, 1.0) * span)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        assert output.read_tree(out) in (old, new)
    assert run_cli("regenerate", "--out", out, "--no-figures").returncode == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


# --- single files and the other commands -------------------------------------------------------

def test_single_file_options_refuse_a_users_file(tmp_path):
    mine = tmp_path / "mine.txt"
    mine.write_text("mine\n")
    cases = [("simulate", "--t-end", "0.01", "--csv", mine), ("simulate", "--t-end", "0.01", "--plot", mine),
             ("check", "--json", mine), ("optimize", "--toml", mine)]
    for args in cases:
        res = run_cli(*args)
        _refused(res, str(mine), "not written by this command")
        assert mine.read_text() == "mine\n"
    res = run_cli("simulate", "--t-end", "0.01", "--csv", mine / "x.csv")
    _refused(res, "lies below")


def test_simulate_rewrites_its_own_files(tmp_path):
    csv, png = tmp_path / "run.csv", tmp_path / "run.png"
    for _ in range(2):
        res = run_cli("simulate", "--t-end", "0.01", "--csv", csv, "--plot", png)
        assert res.returncode == 0, res.stderr
    assert csv.read_text().startswith("t,x,y,z,") and png.read_bytes()[:4] == b"\x89PNG"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.csv", "run.png"]


def test_commands_reading_out_need_a_generated_folder(tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    for cmd in ("figures", "table1", "workspace"):
        res = run_cli(cmd, "--out", mine)
        _refused(res, "no generated output here", "make regenerate")
    assert sorted(p.name for p in mine.iterdir()) == ["notes.txt"]


def test_check_on_a_missing_out_fails_fast_with_a_hint(tmp_path):
    """Refused before any derivation: nothing of the check's report is printed."""
    res = run_cli("check", "--geometry", SKEWED, "--out", tmp_path / "nothing")
    _refused(res, "GEOMETRY=", "OUT=", str(tmp_path / "nothing"))
    assert "Identities" not in res.stdout and "Kernels" not in res.stdout, res.stdout


def test_negative_numbers_in_comma_lists_parse():
    res = run_cli("dk", "--q", "-5,1500,1500")
    _refused(res, "--q", "'-5,1500,1500'", "> 0 mm")


def test_the_committed_output_is_ours():
    assert output.foreign_entries(GENERATED) == []
    assert output.manifest_of(GENERATED / "figures")["made_by"] == output.MARKER
