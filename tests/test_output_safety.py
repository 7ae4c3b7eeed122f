"""``--out`` never deletes or moves what the command did not write (issue 12, item 1).

Refusals happen before anything is computed: the studies are replaced by
functions that fail the test if they are called.
"""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from admittance.analysis import report
from admittance.analysis.cli import main
from admittance.analysis.report import (
    MARKER,
    OutputFolderError,
    ReportFolder,
    check_output_file,
    check_output_folder,
    read_marker,
    write_marker,
)

REPORT_FILES = ("results.json", "report.html", "fig06_trajectories.png", "fig02_diagram.png")


def _never(*args, **kwargs):
    raise AssertionError("the command computed something before refusing its output folder")


@pytest.fixture
def no_compute(monkeypatch):
    """Every study and simulation the commands could start fails the test."""
    from admittance.analysis import analyze, reproduce, sweep

    monkeypatch.setattr(reproduce, "reproduce", _never)
    monkeypatch.setattr(analyze, "analyze", _never)
    monkeypatch.setattr(sweep, "run_sweep", _never)
    monkeypatch.setattr("admittance.diagrams.simulate", _never)


def _tree(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


def _home_like(tmp_path: Path) -> Path:
    home = tmp_path / "home_like"
    (home / "Documents").mkdir(parents=True)
    (home / "Documents" / "thesis.tex").write_text("\\documentclass{article}")
    (home / "notes.txt").write_text("remember")
    return home


def _one_error_line(capsys, command: str) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"admittance {command}: "), err
    assert "Traceback" not in err
    return lines[0]


# -- reproduce: the folder is replaced only when it is the command's own --------------------

def test_reproduce_refuses_a_folder_of_the_users_files_before_computing(
        tmp_path, capsys, no_compute):
    home = _home_like(tmp_path)
    before = _tree(home)
    start = time.perf_counter()
    assert main(["reproduce", "--quick", "--out", str(home)]) == 2
    assert time.perf_counter() - start < 2.0
    line = _one_error_line(capsys, "reproduce")
    assert str(home) in line and "not an admittance output folder" in line
    assert "Documents/" in line
    assert "notes.txt" in line and "choose another output folder (--out)" in line
    assert _tree(home) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["home_like"]  # no temporary left


def test_reproduce_refuses_a_file_and_leaves_it_where_it_is(tmp_path, capsys, no_compute):
    target = tmp_path / "results"
    target.write_text("my data")
    with pytest.raises(SystemExit) as info:  # at parse time
        main(["reproduce", "--out", str(target)])
    assert info.value.code == 2
    line = _one_error_line(capsys, "reproduce")
    assert "is a file" in line and str(target) in line
    with pytest.raises(OutputFolderError, match="is a file, not a folder"):
        ReportFolder(target)
    assert target.read_text() == "my data"
    assert [p.name for p in tmp_path.iterdir()] == ["results"]


@pytest.mark.parametrize("name", [".", ""])
def test_out_dot_is_resolved_up_front(tmp_path, monkeypatch, capsys, no_compute, name):
    cwd = tmp_path / "work"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    # written into (example, sweep): the current folder by its name
    assert check_output_folder(name, "example") == cwd
    assert check_output_folder(name, "sweep") == cwd
    # replaced (reproduce): refused, not failed after the run
    with pytest.raises(OutputFolderError, match="is the current folder"):
        check_output_folder(name, "reproduce")
    assert main(["reproduce", "--quick", "--out", name]) == 2
    assert "is the current folder" in _one_error_line(capsys, "reproduce")
    assert list(cwd.iterdir()) == [] and sorted(p.name for p in tmp_path.iterdir()) == ["work"]
    # a relative name is resolved against the current folder
    with ReportFolder("sub") as f:
        f.write_text("report.html", "x")
    assert (cwd / "sub" / "report.html").read_text() == "x"


def test_the_root_and_a_path_through_a_file_are_refused(tmp_path):
    with pytest.raises(OutputFolderError, match="root of the file system"):
        check_output_folder("/", "reproduce")
    (tmp_path / "afile").write_text("x")
    for kind in ("reproduce", "example", "sweep"):
        with pytest.raises(OutputFolderError, match="afile is a file, not a folder"):
            check_output_folder(tmp_path / "afile" / "out", kind)


def test_an_unwritable_destination_is_found_before_computing(tmp_path, capsys, no_compute):
    # /proc refuses new files even for root
    assert main(["reproduce", "--quick", "--out", "/proc/admittance-test/out"]) == 2
    assert "cannot be written" in _one_error_line(capsys, "reproduce")
    for args in (["example", "--out", "/proc/admittance-test"],
                 ["sweep", "--set", "cost.R=1", "--out", "/proc/admittance-test"]):
        assert main(args) == 2
        assert "cannot be written" in _one_error_line(capsys, args[0])


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_parent_is_refused(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        with pytest.raises(OutputFolderError, match="cannot be written"):
            check_output_folder(ro / "report", "reproduce")
    finally:
        ro.chmod(0o700)


def test_own_outputs_are_replaced_and_nothing_else(tmp_path):
    # an earlier version's report folder: results.json, report.html, figures, no marker
    legacy = tmp_path / "legacy"
    legacy.mkdir()
    for name in (*REPORT_FILES, "learning_Q2_cost.png"):
        (legacy / name).write_text("old")
    assert check_output_folder(legacy) == legacy
    with ReportFolder(legacy) as f:
        f.write_text("report.html", "new")
    assert sorted(p.name for p in legacy.iterdir()) == [MARKER, "report.html"]
    # our own (marked) output is replaced again
    with ReportFolder(legacy) as f:
        f.write_text("results.json", "{}")
    assert read_marker(legacy)["files"] == ["results.json"]
    # ... but not once the user put a file of theirs into it
    (legacy / "my_notes.txt").write_text("mine")
    with pytest.raises(OutputFolderError, match=r"did not write \(my_notes.txt\)"):
        ReportFolder(legacy)
    # a legacy-looking folder with anything else in it is not ours
    for extra in ("notes.txt", "sub/"):
        other = tmp_path / f"other_{extra.strip('/')}"
        other.mkdir()
        for name in REPORT_FILES:
            (other / name).write_text("old")
        if extra.endswith("/"):
            (other / extra).mkdir()
        else:
            (other / extra).write_text("x")
        with pytest.raises(OutputFolderError, match="not an admittance output folder"):
            check_output_folder(other, "reproduce")
    # results.json alone is not a report folder
    half = tmp_path / "half"
    half.mkdir()
    (half / "results.json").write_text("{}")
    with pytest.raises(OutputFolderError):
        check_output_folder(half)
    # another command's output is not replaced by a report
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    write_marker(sweep, "sweep", ["points"])
    with pytest.raises(OutputFolderError, match="output of 'admittance sweep'"):
        check_output_folder(sweep, "reproduce")
    # an empty folder and a new one are fine
    (tmp_path / "empty").mkdir()
    assert check_output_folder(tmp_path / "empty") == tmp_path / "empty"
    assert check_output_folder(tmp_path / "new" / "deeper") == tmp_path / "new" / "deeper"
    assert not (tmp_path / "new").exists()  # checking creates nothing


@pytest.mark.slow
def test_reproduce_replaces_an_earlier_versions_report_and_marks_it(tmp_path, capsys,
                                                                    monkeypatch):
    """The one real run of this file (about 15 s): through the command, end to end."""
    out = tmp_path / "paper-reproduction"
    out.mkdir()
    for name in (*REPORT_FILES, "fig99_gone.png"):
        (out / name).write_text("an earlier version's report")
    assert main(["reproduce", "--quick", "--out", str(out)]) == 0
    capsys.readouterr()
    marker = read_marker(out)
    assert marker["kind"] == "reproduce" and marker["state"] == "complete"
    names = sorted(p.name for p in out.iterdir() if p.name != MARKER)
    assert marker["files"] == names and "fig99_gone.png" not in names
    assert json.loads((out / "results.json").read_text())["learning"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["paper-reproduction"]
    # the user adds a file: the next run refuses before computing
    (out / "my_notes.txt").write_text("mine")
    from admittance.analysis import reproduce

    monkeypatch.setattr(reproduce, "reproduce", _never)
    assert main(["reproduce", "--quick", "--out", str(out)]) == 2
    assert "my_notes.txt" in _one_error_line(capsys, "reproduce")


def test_a_foreign_file_appearing_during_the_run_is_not_replaced(tmp_path):
    out = tmp_path / "report"
    folder = ReportFolder(out)
    folder.write_text("report.html", "new")
    out.mkdir()
    (out / "thesis.tex").write_text("mine")
    with pytest.raises(OutputFolderError, match="changed during the run"):
        folder.commit()
    assert _tree(out) == {"thesis.tex": b"mine"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]


# -- leftovers of killed runs -----------------------------------------------------------------

_HOLD = textwrap.dedent("""
    import sys, time
    from admittance.analysis.report import ReportFolder
    folder = ReportFolder(sys.argv[1])
    folder.write_text("results.json", "{}")
    print(folder.tmp, flush=True)
    time.sleep(600)
""")


def _holder(dest: Path) -> tuple[subprocess.Popen, Path]:
    proc = subprocess.Popen([sys.executable, "-c", _HOLD, str(dest)], stdout=subprocess.PIPE,
                            text=True)
    tmp = Path(proc.stdout.readline().strip())
    assert tmp.is_dir() and tmp.parent == dest.parent
    return proc, tmp


def test_a_killed_runs_temporary_is_removed_by_the_next_run_a_live_one_is_not(tmp_path):
    dest = tmp_path / "report"
    killed, killed_tmp = _holder(dest)
    live, live_tmp = _holder(dest)
    try:
        killed.send_signal(signal.SIGKILL)
        killed.wait(10)
        with ReportFolder(dest) as f:
            f.write_text("report.html", "x")
        assert not killed_tmp.exists()
        assert live_tmp.is_dir() and (live_tmp / "results.json").exists()  # still running
    finally:
        live.kill()
        live.wait(10)
    ReportFolder(dest).discard()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]


def test_unmarked_leftovers_of_earlier_versions(tmp_path):
    dest = tmp_path / "report"
    hour_ago = time.time() - 2 * report.UNMARKED_TEMPORARY_AGE

    def folder(name, files, old=True):
        path = tmp_path / name
        path.mkdir()
        for f in files:
            (path / f).write_text("x")
        if old:
            os.utime(path, (hour_ago, hour_ago))
        return path

    stale = folder(".report.a1b2c3d4", ["results.json", "fig06_x.png"])
    recent = folder(".report.e5f6g7h8", ["results.json"], old=False)  # maybe a live run's
    users = folder(".report.zzzzzzzz", ["thesis.tex"])  # not a report's files
    old_name = folder(".report.old", ["results.json", "report.html"])
    users_old = folder(".report.old.0123456789abcdef", ["thesis.tex"])
    other_dest = folder(".report.v2.a1b2c3d4", ["results.json"])  # report.v2's, not ours
    with ReportFolder(dest) as f:
        f.write_text("report.html", "x")
    assert not stale.exists() and not old_name.exists()
    for kept in (recent, users, users_old, other_dest):
        assert kept.exists(), kept.name


# -- concurrent commits to one destination ----------------------------------------------------

_COMMITTER = textwrap.dedent("""
    import contextlib, sys, time
    from pathlib import Path
    from admittance.analysis import report
    dest, tag, sync, lock = sys.argv[1], sys.argv[2], Path(sys.argv[3]), sys.argv[4]
    if lock == "nolock":  # the retry path of file systems without flock
        report._locked = lambda folder: contextlib.nullcontext()
    (sync / f"ready-{tag}").touch()
    while not (sync / "go").exists():  # all four start together, after their imports
        time.sleep(0.001)
    start, done = time.perf_counter(), 0
    for i in range(10):
        with report.ReportFolder(dest) as folder:  # a report's worth of files
            for name in NAMES:
                folder.write_text(name, f"{tag}-{i}")
        done += 1
    print(done, time.perf_counter() - start)
""").replace("NAMES", repr(["results.json", "report.html"]
                           + [f"fig{k:02d}_x.png" for k in range(20)]))


@pytest.mark.parametrize("lock", ["flock", "nolock"])
def test_concurrent_commits_to_one_destination_all_succeed(tmp_path, lock):
    """4 processes x 10 commits of 22 files to one destination (an earlier version lost
    about a quarter of them to FileNotFoundError and 'Directory not empty')."""
    out, sync = tmp_path / "out", tmp_path / "sync"
    out.mkdir()
    sync.mkdir()
    dest = out / "SAME"
    procs = [subprocess.Popen([sys.executable, "-c", _COMMITTER, str(dest), f"p{k}",
                               str(sync), lock], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for k in range(4)]
    deadline = time.monotonic() + 60
    while len(list(sync.glob("ready-*"))) < 4 and time.monotonic() < deadline:
        time.sleep(0.01)
    (sync / "go").touch()
    outs = [p.communicate(timeout=120) for p in procs]
    for p, (stdout, err) in zip(procs, outs):
        assert p.returncode == 0, err
        assert stdout.split()[0] == "10", err
    walls = [float(stdout.split()[1]) for stdout, _ in outs]
    print(f"{lock}: 4 processes x 10 commits, each process done in "
          + ", ".join(f"{w:.3f}" for w in walls) + " s")
    files = _tree(dest)
    names = ["results.json", "report.html"] + [f"fig{k:02d}_x.png" for k in range(20)]
    assert sorted(files) == sorted([MARKER, *names])
    tags = {v for k, v in files.items() if k != MARKER}
    assert len(tags) == 1  # one complete set, not a mix
    assert sorted(json.loads(files[MARKER])["files"]) == sorted(names)
    assert [p.name for p in out.iterdir()] == ["SAME"]  # no temporaries, no .old


# -- example: writes its two files into a folder that may hold others -------------------------

def test_example_writes_beside_the_users_files_and_only_its_own(tmp_path, capsys):
    out = _home_like(tmp_path)
    before = _tree(out)
    assert main(["example", "--out", str(out), "--t-final", "0.2", "--dt", "0.002"]) == 0
    after = _tree(out)
    assert {k: after[k] for k in before} == before
    assert sorted(set(after) - set(before)) == [MARKER, "example.npz", "example.png"]
    # rewriting its own files is fine
    assert main(["example", "--out", str(out), "--t-final", "0.2", "--dt", "0.002"]) == 0
    capsys.readouterr()


def test_example_refuses_to_overwrite_an_example_file_it_did_not_write(
        tmp_path, capsys, no_compute):
    out = _home_like(tmp_path)
    (out / "example.png").write_bytes(b"my own picture")
    assert main(["example", "--out", str(out)]) == 2
    line = _one_error_line(capsys, "example")
    assert "example.png" in line and "did not write" in line
    assert (out / "example.png").read_bytes() == b"my own picture"
    # one the user changed after admittance wrote it
    changed = tmp_path / "changed"
    changed.mkdir()
    (changed / "example.png").write_bytes(b"ours")
    write_marker(changed, "example", ["example.png", "example.npz"],
                 sha256={"example.png": "0" * 64})
    with pytest.raises(OutputFolderError, match="changed after admittance wrote it"):
        check_output_folder(changed, "example")
    # an earlier version's example folder (its two files and nothing else) is ours
    legacy = tmp_path / "legacy"
    legacy.mkdir()
    (legacy / "example.png").write_bytes(b"old")
    (legacy / "example.npz").write_bytes(b"old")
    assert check_output_folder(legacy, "example") == legacy
    # another command's folder
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    write_marker(sweep, "sweep", ["points"])
    with pytest.raises(OutputFolderError, match="output of 'admittance sweep'"):
        check_output_folder(sweep, "example")


def test_example_and_sweep_refuse_an_out_that_is_a_file(tmp_path, capsys, no_compute):
    target = tmp_path / "afile"
    target.write_text("mine")
    for args in (["example", "--out", str(target)],
                 ["sweep", "--set", "cost.R=1", "--out", str(target)]):
        with pytest.raises(SystemExit) as info:
            main(args)
        assert info.value.code == 2
        line = _one_error_line(capsys, args[0])
        assert "is a file" in line and str(target) in line
    assert target.read_text() == "mine"


# -- sweep: resumable in its own folder only --------------------------------------------------

def test_sweep_folder_is_resumed_only_when_it_is_a_sweeps(tmp_path, capsys, monkeypatch):
    from admittance.analysis.sweep import run_sweep

    home = _home_like(tmp_path)
    with pytest.raises(OutputFolderError, match="not a sweep folder"):
        run_sweep(_never, [{"cost.R": 1.0}], home, progress=None)
    monkeypatch.setattr("admittance.analysis.sweep.run_sweep", _never)
    assert main(["sweep", "--set", "cost.R=1", "--out", str(home)]) == 2
    assert "not a sweep folder" in _one_error_line(capsys, "sweep")
    assert sorted(_tree(home)) == ["Documents/thesis.tex", "notes.txt"]
    monkeypatch.undo()
    # an earlier version's sweep folder: points/*.json, no marker
    legacy = tmp_path / "legacy"
    (legacy / "points").mkdir(parents=True)
    (legacy / "points" / "0123456789abcdef.json").write_text("{}")
    run_sweep(_identity, [], legacy, progress=None)
    assert read_marker(legacy)["kind"] == "sweep"
    # a report folder is not a sweep's
    rep = tmp_path / "rep"
    rep.mkdir()
    write_marker(rep, "reproduce", [])
    with pytest.raises(OutputFolderError, match="output of 'admittance reproduce'"):
        check_output_folder(rep, "sweep")


def _identity(point):
    return dict(point)


# -- analyze --json -----------------------------------------------------------------------------

def test_analyze_json_refuses_a_folder_and_overwrites_a_named_file(
        tmp_path, capsys, monkeypatch):
    from admittance.analysis import analyze

    with pytest.raises(SystemExit) as info:
        main(["analyze", "--json", str(tmp_path)])
    assert info.value.code == 2
    assert "is a folder" in _one_error_line(capsys, "analyze")
    with pytest.raises(OutputFolderError, match="names a folder"):
        check_output_file(str(tmp_path / "new") + "/")

    class Fake:
        def text(self):
            return "report"

        def as_dict(self):
            return {"entries": [1.0]}

    monkeypatch.setattr(analyze, "analyze", lambda scenario: Fake())
    target = tmp_path / "analysis.json"
    target.write_text("old")
    assert main(["analyze", "--json", str(target)]) == 0
    assert json.loads(target.read_text()) == {"entries": [1.0]}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["analysis.json"]
