"""Regeneration: deterministic, atomic, fresh, and for any geometry (not only the paper's)."""

import json
import os
import shutil

import pytest

from derive import output
from derive.autodiff import sx as casadi_export
from tests.conftest import GENERATED, ROOT, SKEWED, run_cli

# an earlier output folder of ours: its manifest lists what it holds
PREVIOUS = {"manifest.json": b'{"made_by": "tricept-derive", "files": {"old.txt": ""}}\n', "old.txt": b"previous"}


def _tree(folder):
    return output.read_tree(folder)


def _casadi_files(name):
    return [f"casadi/{name}_{fn}.casadi" for fn in casadi_export.EXPORTED]


def test_committed_output_is_fresh(hp1_generated):
    assert output.differences(hp1_generated.files, GENERATED, skip=("figures",)) == []


@pytest.mark.thorough
def test_regeneration_is_byte_identical_across_processes(tmp_path):
    """Two runs in separate interpreters with different hash seeds write the same bytes."""
    outs = []
    for seed in ("1", "4242"):
        out = tmp_path / f"out{seed}"
        env = {**os.environ, "PYTHONHASHSEED": seed}
        res = run_cli("regenerate", "--out", out, env=env)
        assert res.returncode == 0, res.stderr
        outs.append(_tree(out))
    assert outs[0] == outs[1]  # the figures too: their PNGs are byte-stable
    assert outs[0] == _tree(GENERATED)
    kernels = sorted(p for p in outs[0] if not p.startswith(("figures/", "linuxcnc/")))
    assert kernels == sorted(
        [
            "REPORT.md",
            "c/CMakeLists.txt",
            "c/tricept.c",
            "c/tricept.h",
            "manifest.json",
            "python/tricept.py",
            *_casadi_files("tricept"),
        ]
    )
    assert "linuxcnc/triceptkins.c" in outs[0] and "linuxcnc/manifest.json" in outs[0]
    assert "figures/manifest.json" in outs[0] and "figures/fig6_ellipses.png" in outs[0]


def test_freshness_names_what_is_stale(hp1_generated, tmp_path):
    out = tmp_path / "gen"
    shutil.copytree(GENERATED, out)
    assert output.differences(hp1_generated.files, out, skip=("figures",)) == []
    path = out / "c" / "tricept.c"
    path.write_text(path.read_text().replace("TRICEPT_R(1.0)", "TRICEPT_R(1.00)", 1))
    (out / "python" / "tricept.py").unlink()
    (out / "extra.txt").write_text("x")
    assert output.differences(hp1_generated.files, out, skip=("figures",)) == [
        "c/tricept.c",
        "extra.txt",
        "python/tricept.py",
    ]


def test_hand_edited_files_are_those_whose_hash_the_manifests_do_not_record(tmp_path):
    out = tmp_path / "gen"
    shutil.copytree(GENERATED, out)
    assert output.edited_by_hand(out) == []
    for rel in ("c/tricept.c", "linuxcnc/tricept.ini", "figures/fig2_workspace.png"):
        (out / rel).write_bytes((out / rel).read_bytes() + b"\n")
    (out / "python" / "tricept.py").unlink()  # missing is not edited
    assert output.edited_by_hand(out) == ["c/tricept.c", "figures/fig2_workspace.png", "linuxcnc/tricept.ini"]
    assert output.edited_by_hand(out, skip=("figures",)) == ["c/tricept.c", "linuxcnc/tricept.ini"]
    assert output.edited_by_hand(out / "linuxcnc") == ["tricept.ini"]
    output.write_tree(PREVIOUS, tmp_path / "old")  # a manifest without hashes names nothing
    assert output.edited_by_hand(tmp_path / "old") == [] and output.edited_by_hand(tmp_path) == []


def test_regenerate_names_each_hand_edited_file_it_replaces(tmp_path):
    """One line on stderr per edited file, before the folder is replaced; the kept figures are
    neither named nor replaced."""
    out = tmp_path / "gen"
    shutil.copytree(GENERATED, out)
    edited = {
        rel: (out / rel).read_bytes() + b"/* mine */\n"
        for rel in ("c/tricept.c", "linuxcnc/tricept.hal", "figures/fig6_ellipses.png")
    }
    for rel, data in edited.items():
        (out / rel).write_bytes(data)
    phases = tmp_path / "phases.json"
    assert run_cli("regenerate", "--out", out, "--phases", out / "phases.json").returncode == 2  # OUT is replaced
    res = run_cli("regenerate", "--out", out, "--no-figures", "--phases", phases)
    assert res.returncode == 0, res.stderr
    notes = res.stderr.splitlines()
    assert len(notes) == 2 and all(
        n.startswith("note: ") and "edited by hand" in n and "replaced" in n for n in notes
    ), res.stderr
    assert str(out / "c" / "tricept.c") in notes[0] and str(out / "linuxcnc" / "tricept.hal") in notes[1]
    assert _tree(out) == {**_tree(GENERATED), "figures/fig6_ellipses.png": edited["figures/fig6_ellipses.png"]}
    assert output.edited_by_hand(out, skip=("figures",)) == []
    # --phases: the CPU seconds of each stage of this run, which add up to at most the whole
    record = json.loads(phases.read_text(encoding="utf-8"))
    assert record["made_by"] == output.MARKER and record["figures"] == "kept"
    cpu = record["cpu_s"]
    assert {"derivation and the kernels' IR", "lowering (CSE, scheduling)", "backend c", "backend linuxcnc"} <= set(cpu)
    assert all(s >= 0 for s in cpu.values()) and 0 < sum(cpu.values()) <= record["total_cpu_s"] + 0.01


def test_a_failed_write_leaves_the_folder_as_it_was(tmp_path, monkeypatch, hp1_generated):
    out = tmp_path / "gen"
    output.write_tree(PREVIOUS, out)
    calls = {"n": 0}
    real = type(out).write_bytes

    def flaky(self, *a, **kw):
        calls["n"] += 1
        if calls["n"] == 3:
            raise OSError("disk full")
        return real(self, *a, **kw)

    monkeypatch.setattr(type(out), "write_bytes", flaky)
    with pytest.raises(OSError, match="disk full"):
        output.write_tree(hp1_generated.files, out)
    monkeypatch.undo()
    assert _tree(out) == PREVIOUS
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gen"]  # no temporary folders left


def test_a_successful_write_replaces_the_folder_whole(tmp_path, hp1_generated):
    out = tmp_path / "gen"
    output.write_tree(PREVIOUS, out)
    output.write_tree(hp1_generated.files, out)
    assert sorted(_tree(out)) == sorted(hp1_generated.files)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gen"]


@pytest.mark.thorough
def test_non_equilateral_geometry_regenerates_and_passes_the_check(skewed_out, tmp_path):
    out = skewed_out  # `regenerate --geometry skewed.toml`, run once for the session (conftest.py)
    assert sorted(output.read_tree(out, skip=("figures", "linuxcnc"))) == sorted(
        [
            "REPORT.md",
            "c/CMakeLists.txt",
            "c/skewed.c",
            "c/skewed.h",
            "manifest.json",
            "python/skewed.py",
            *_casadi_files("skewed"),
        ]
    )
    header = (out / "c" / "skewed.h").read_text()
    assert "skewed_status skewed_jinv(" in header and "SKEWED_USE_FLOAT" in header
    res = run_cli("check", "--geometry", SKEWED, "--out", out, "--json", tmp_path / "skewed.json")
    assert res.returncode == 0, res.stdout + res.stderr
    assert "check: passed" in res.stdout
    assert "These concern the printed paper, not 'skewed'" in res.stdout  # the errata are the paper's


@pytest.mark.thorough
def test_check_fails_on_stale_output(tmp_path):
    out = tmp_path / "gen"
    shutil.copytree(GENERATED, out)
    (out / "REPORT.md").write_text("edited by hand\n")
    res = run_cli("check", "--out", out)
    assert res.returncode == 1
    assert "stale, missing or extra: REPORT.md" in res.stdout and "check: FAILED" in res.stdout


def test_cli_help_and_usage():
    res = run_cli("--help")
    assert res.returncode == 0 and "regenerate" in res.stdout and "check" in res.stdout
    for sub in ("regenerate", "check"):
        res = run_cli(sub, "--help")
        assert res.returncode == 0 and "--geometry" in res.stdout and "--out" in res.stdout
    res = run_cli("check", "--points", "10")
    assert res.returncode == 2 and "--points" in res.stderr
    res = run_cli("frobnicate")
    assert res.returncode == 2


def test_makefile_targets_exist():
    text = (ROOT / "Makefile").read_text()
    for target in ("regenerate:", "check:", "test:", "help:"):
        assert target in text
