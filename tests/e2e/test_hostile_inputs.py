"""Hostile inputs, grouped by class: files that are not regular files, names that would escape the
output folder, shadowed names, output targets that must not be replaced. Each refusal is one line
naming the file or flag, with exit code 2, and nothing is written."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from parafoil_rl import files
from parafoil_rl.app.cli import main


@pytest.fixture
def fifo(tmp_path) -> Path:
    path = tmp_path / "pipe.toml"
    os.mkfifo(path)
    return path


# --- inputs that are not regular files: refused at once, never read (a FIFO would block) ---------


@pytest.mark.parametrize("flag", ["--scenario", "--disturbance"])
def test_a_fifo_or_device_as_an_input_file_is_refused_without_blocking(flag, fifo, capsys):
    for target in (str(fifo), "/dev/zero"):
        assert main(["plan", "--start", "100", "100", flag, target]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and target in err and "not a regular file" in err


def test_a_folder_as_a_scenario_is_not_called_missing(tmp_path, capsys):
    assert main(["plan", "--start", "100", "100", "--scenario", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "is a folder" in err and "no such file" not in err


def test_a_deeply_nested_toml_names_its_file(tmp_path, capsys):
    path = tmp_path / "deep.toml"
    path.write_text("a = " + "[" * 600 + "]" * 600 + "\n")
    assert main(["plan", "--start", "100", "100", "--scenario", str(path)]) == 2
    assert f"{path}: nested too deeply" in capsys.readouterr().err


def test_read_limited_never_reads_past_its_limit(tmp_path):
    big = tmp_path / "big.toml"
    big.write_bytes(b"x" * 101)
    with pytest.raises(files.InputError, match="larger than 100 bytes"):
        files.read_limited(big, 100)
    assert files.read_limited(big, 101) == b"x" * 101


# --- names: a shipped name shadowing a local folder is said -------------------------------------


def test_a_local_folder_named_like_a_shipped_planner_gets_a_warning(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "itd3-env1").mkdir()
    from parafoil_rl.policy.store import resolve

    with pytest.warns(UserWarning, match=r"shipped planner of that name is used, not \./itd3-env1"):
        stem = resolve("itd3-env1")
    assert "zoo" in str(stem)


# --- outputs: a device, a FIFO or a folder is never replaced; a symlink is written through ------


def test_an_output_that_is_not_a_regular_file_is_refused_and_left_alone(tmp_path, fifo):
    for target in (Path("/dev/null"), fifo, tmp_path):
        before = os.stat(target).st_mode
        with pytest.raises(files.OutputError, match="refusing to replace|is a folder"):
            files.atomic_write(target, "{}")
        assert os.stat(target).st_mode == before and not stat.S_ISREG(os.stat(target).st_mode)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left


def test_evaluate_json_to_a_device_fails_before_the_work(capsys):
    assert main(["evaluate", "--tests", "5", "--json", "/dev/full"]) == 2
    err = capsys.readouterr().err
    assert "--json /dev/full" in err and "not a regular file" in err
    assert stat.S_ISCHR(os.stat("/dev/full").st_mode)


def test_a_symlink_output_is_written_through(tmp_path):
    real = tmp_path / "real.json"
    real.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(real)
    files.write_json(link, {"a": float("nan"), "b": [1, float("inf")]})
    assert link.is_symlink() and real.read_text() == '{\n  "a": null,\n  "b": [\n    1,\n    null\n  ]\n}\n'


def test_two_writers_of_one_target_use_their_own_temporaries(tmp_path):
    target = tmp_path / "out.onnx"
    with files.atomic_output(target) as a, files.atomic_output(target) as b:
        assert a != b and a.suffix == b.suffix == ".onnx"
        a.write_text("a")
        b.write_text("b")
    assert (
        target.read_text() == "a" and sorted
    )  # the last to finish (the outer one) wins, whole(p.name for p in tmp_path.iterdir()) == ["out.onnx"]


def _dead_pid() -> int:
    import subprocess
    import sys

    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_sweep_removes_what_a_killed_writer_left_and_keeps_a_live_one(tmp_path):
    dead = _dead_pid()
    (tmp_path / f".state.{dead}.abcd1234.tmp.npz").write_text("x")
    (tmp_path / f"state.npz.tmp{dead}").write_text("x")
    live = tmp_path / f".state.{os.getpid()}.efgh5678.tmp.npz"
    live.write_text("x")
    (tmp_path / "state.npz").write_text("keep")
    removed = files.sweep_temporaries(tmp_path)
    assert len(removed) == 2 and sorted(p.name for p in tmp_path.iterdir()) == sorted([live.name, "state.npz"])


def test_the_next_write_of_a_target_removes_a_killed_writers_temporary(tmp_path):
    stale = tmp_path / f".report.{_dead_pid()}.abcd1234.tmp.json"
    stale.write_text("half")
    files.write_json(tmp_path / "report.json", {"ok": True})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.json"]


# --- manifests and arrays: one schema, one line naming the file and the field ---------------------


def _copy_shipped(tmp_path, edit) -> Path:
    import json
    import shutil

    from parafoil_rl.policy.store import resolve

    stem = resolve("itd3-env1")
    folder = tmp_path / "model"
    folder.mkdir()
    shutil.copy(stem.with_suffix(".npz"), folder / "policy.npz")
    manifest = json.loads(stem.with_suffix(".json").read_text())
    edit(manifest)
    (folder / "policy.json").write_text(json.dumps(manifest))
    return folder


@pytest.mark.parametrize(
    "edit, words",
    [
        (lambda m: m["scenario"].update(reward="x"), "field 'reward': must be a table"),
        (lambda m: m["scenario"].update(name="../../x"), "field 'name'"),
        (lambda m: m.update(hidden="big"), "field 'hidden'"),
    ],
)
def test_a_wrong_typed_manifest_field_is_one_line(tmp_path, capsys, edit, words):
    folder = _copy_shipped(tmp_path, edit)
    assert main(["plan", "--model", str(folder), "--start", "100", "100", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(folder) in err and words in err
    assert not (tmp_path / "o").exists()


def test_a_complex_or_text_array_is_refused_not_cast(tmp_path):
    import numpy as np

    from parafoil_rl.policy import checkpoint as ckpt

    good = {"w": np.zeros((2, 3), np.float32)}
    for bad in (np.zeros((2, 3), np.complex64), np.full((2, 3), "a")):
        ckpt.save(tmp_path / "p", {"w": bad}, {"kind": "test"})
        with pytest.raises(ckpt.CheckpointError, match=r"array \['w'\] has dtype"):
            ckpt.load(tmp_path / "p", good)


def test_the_same_model_twice_counts_once_with_a_warning(capsys):
    from parafoil_rl.evaluation.evaluate import expand_models
    from parafoil_rl.policy.store import resolve

    json_path = str(resolve("itd3-env1").with_suffix(".json"))
    with pytest.warns(UserWarning, match="counted once"):
        assert expand_models(["itd3-env1", json_path, "itd3-env1"]) == ["itd3-env1"]


def test_plan_into_an_unusable_out_fails_before_the_flight(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["plan", "--start", "100", "100", "--out", str(blocker / "sub")]) == 2
    err = capsys.readouterr()
    assert f"--out {blocker / 'sub'}: cannot be created" in err.err and "outcome" not in err.out


@pytest.mark.parametrize("name", ["../../x", "/abs/x", "nul\x00x", ".."])
def test_a_ship_name_is_never_a_path(tmp_path, capsys, name):
    argv = ["reproduce", "--only", "itd3-env1", "--skip-train", "--runs", str(tmp_path / "runs")]
    assert main([*argv, "--ship", str(tmp_path / "ship"), "--ship-as", f"itd3-env1={name}"]) == 2
    assert "--ship-as" in capsys.readouterr().err and not (tmp_path / "ship").exists()


def test_a_killed_writers_folders_are_removed_by_the_next_one(tmp_path):
    dead = _dead_pid()
    (tmp_path / f".parafoil-report.{dead}.abcd1234.tmpdir").mkdir()
    (tmp_path / f".parafoil-report.old-{dead}").mkdir()
    live = tmp_path / f".parafoil-report.{os.getpid()}.efgh5678.tmpdir"
    live.mkdir()
    new = files.temporary_folder(tmp_path, "parafoil-report")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([live.name, new.name])


@pytest.mark.parametrize("command", ["evaluate", "demo"])
def test_a_batch_too_large_for_memory_is_refused_before_any_work(command, tmp_path, capsys):
    argv = [command, "--tests", "1000000"] + (["--out", str(tmp_path / "r")] if command == "demo" else [])
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "--tests 1,000,000" in err and "GiB of memory" in err and not (tmp_path / "r").exists()


def test_evaluate_output_paths_are_checked_before_any_flight(tmp_path, capsys):
    a_file = tmp_path / "f"
    a_file.write_text("x")
    for argv, words in (
        (["--out", str(a_file)], "not a folder"),
        (["--out", str(tmp_path / "o"), "--json", str(tmp_path / "x.json")], "not both"),
    ):
        assert main(["evaluate", "--tests", "5", *argv]) == 2
        err = capsys.readouterr().err
        assert words in err and len([line for line in err.splitlines() if "error" in line]) == 1, err
    assert not (tmp_path / "o").exists() and not (tmp_path / "x.json").exists()
