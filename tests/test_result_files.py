"""Result files a user got wrong are refused with a ResultFileError naming the file (issue 12).

Every way a file given to ``load_result`` can be unusable (missing, a folder,
unreadable, empty, truncated, damaged, foreign, newer, inconsistent) raises
:class:`ResultFileError` whose message names the path and the reason; nothing
in a file is ever executed; a good file still loads.
"""

import functools
import io
import json
import os
import pickle
import struct
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from admittance.blocks import AdmittanceError, Gain, Integrator, Logger
from admittance.diagrams import Diagram, ResultFileError, SimulationResult, load_result, simulate

FORMAT = "admittance-result-1"


def small_diagram() -> Diagram:
    d = Diagram("decay")
    x, k = d.add(Integrator(2, initial=[1.0, 2.0], name="robot"), Gain(-0.5, shape=2, name="k"))
    d.connect(x.outputs.y, k.inputs.u)
    d.connect(k.outputs.y, x.inputs.u)
    d.add(Logger({"q": 2}, name="scope"))
    d.connect("robot.y", "scope.q")
    return d


@functools.cache
def genuine_bytes() -> bytes:
    """The bytes of a result file written by SimulationResult.save from a real simulation."""
    res = simulate(small_diagram(), 0.5, dt=0.01)
    with tempfile.TemporaryDirectory() as folder:
        return res.save(Path(folder) / "run.npz").read_bytes()


@pytest.fixture
def good(tmp_path) -> Path:
    path = tmp_path / "good.npz"
    path.write_bytes(genuine_bytes())
    return path


def write_npz(path: Path, index, **arrays) -> Path:
    """An archive like SimulationResult.save writes, with any index and arrays."""
    raw = index if isinstance(index, bytes) else json.dumps(index).encode()
    np.savez_compressed(path, index=np.frombuffer(raw, dtype=np.uint8), **arrays)
    return path


def index_of(signals=(), states=(), events=(), meta=None, fmt=FORMAT) -> dict:
    return {"format": fmt, "signals": [list(p) for p in signals],
            "states": [list(p) for p in states], "events": [list(p) for p in events],
            "meta": {} if meta is None else meta}


def refused(path, *reasons: str) -> ResultFileError:
    """Load ``path`` (both entry points), expect a ResultFileError naming it and ``reasons``."""
    with pytest.raises(ResultFileError) as info:
        load_result(path)
    with pytest.raises(ResultFileError):
        SimulationResult.load(path)
    err = info.value
    msg = str(err)
    assert str(path) in msg, msg
    assert err.path == Path(path)
    for reason in reasons:
        assert reason in msg, msg
    assert isinstance(err, AdmittanceError) and isinstance(err, ValueError)
    return err


# -- good files ---------------------------------------------------------------------
def test_a_genuine_result_round_trips(tmp_path):
    res = simulate(small_diagram(), 1.0, dt=0.01)
    path = res.save(tmp_path / "run")  # .npz is appended
    assert path.name == "run.npz"
    back = load_result(path)
    np.testing.assert_array_equal(back.t, res.t)
    assert set(back) == set(res)
    for name in res:
        np.testing.assert_array_equal(back[name], res[name])
        assert back[name].shape[0] == len(back.t)
    assert back.meta == res.meta
    np.testing.assert_array_equal(back.states["robot"], res.states["robot"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.npz"]


def test_an_empty_result_and_events_of_any_length_round_trip(tmp_path):
    res = SimulationResult(np.zeros(0), {"a.y": np.zeros((0, 3))},
                           events={"zoh": np.array([0.0, 0.1, 0.2])}, meta={"x": [1, 2]})
    back = load_result(res.save(tmp_path / "empty_run.npz"))
    assert len(back.t) == 0 and back["a.y"].shape == (0, 3)
    np.testing.assert_array_equal(back.events["zoh"], [0.0, 0.1, 0.2])
    assert back.meta == {"x": [1, 2]}


# -- the file system ----------------------------------------------------------------
def test_a_missing_file(tmp_path):
    err = refused(tmp_path / "nope.npz", "does not exist", "check the path")
    assert isinstance(err.__cause__, FileNotFoundError)


def test_a_missing_file_whose_npz_sibling_exists_gets_a_hint(tmp_path, good):
    path = good.with_suffix("")  # "good" while "good.npz" exists
    refused(path, "does not exist", f"did you mean '{good}'")


def test_a_folder(tmp_path, good):
    folder = tmp_path / "results.npz"
    folder.mkdir()
    refused(folder, "is a folder", "give the path of a .npz file", "holds none")
    refused(tmp_path, "is a folder", "good.npz")  # it lists the result files inside


def test_an_unreadable_file(tmp_path, good, monkeypatch):
    import admittance.diagrams.result as result_module

    def denied(path, mode="r", *args, **kwargs):
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setattr(result_module, "open", denied, raising=False)
    err = refused(good, "cannot be read", "permission denied", "permissions")
    assert isinstance(err.__cause__, PermissionError)


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0,
                    reason="needs a POSIX user whom file permissions apply to (not root)")
def test_an_unreadable_file_for_real(good):
    good.chmod(0)
    try:
        refused(good, "permission denied")
    finally:
        good.chmod(0o644)


# -- not a result file --------------------------------------------------------------
def test_an_empty_file(tmp_path):
    path = tmp_path / "empty.npz"
    path.touch()
    refused(path, "is empty (0 bytes)", "save the result again")


@pytest.mark.parametrize("keep", [0.25, 0.5, 0.9, 0.999])
def test_a_truncated_file(good, keep):
    data = good.read_bytes()
    good.write_bytes(data[:int(len(data) * keep)])
    err = refused(good, "is truncated", "copy the file again")
    assert isinstance(err.__cause__, zipfile.BadZipFile)


def test_a_foreign_npz(tmp_path):
    path = tmp_path / "other.npz"
    np.savez(path, a=np.arange(3), b=np.eye(2))
    refused(path, "not an admittance result file", "without the 'index' entry", "numpy.load")


def test_a_foreign_npz_with_another_index(tmp_path):
    path = tmp_path / "other.npz"
    np.savez(path, index=np.arange(4.0))
    refused(path, "not an admittance result file", "'index' entry is not the JSON text")
    np.savez(path, index=np.frombuffer(b'{"format": "x"}', dtype=np.uint8))
    refused(path, "not an admittance result file", "format 'x'")


def test_a_npy_file(tmp_path):
    path = tmp_path / "array.npy"
    np.save(path, np.arange(10.0))
    refused(path, "not an admittance result file", "single NumPy array (.npy")


def test_a_text_file_named_npz(tmp_path):
    path = tmp_path / "notes.npz"
    path.write_text("t,q\n0,1\n0.1,2\n")
    refused(path, "not an admittance result file", "a text file")


def test_other_bytes(tmp_path):
    path = tmp_path / "noise.npz"
    path.write_bytes(bytes(range(256)))
    refused(path, "not an admittance result file", "not a .npz archive")


def test_a_plain_zip_without_arrays(tmp_path):
    path = tmp_path / "plain.npz"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("index", json.dumps(index_of()))
    refused(path, "not an admittance result file")


# -- nothing in a file is executed ----------------------------------------------------
class Trap:
    """An object whose unpickling would create a folder (proof that code ran)."""

    def __init__(self, sentinel: Path):
        self.sentinel = sentinel

    def __reduce__(self):
        return os.mkdir, (str(self.sentinel),)


def test_pickled_objects_are_never_loaded(tmp_path):
    sentinel = tmp_path / "code-ran"
    path = tmp_path / "objects.npz"
    trap = np.empty(3, dtype=object)
    trap[:] = [Trap(sentinel)] * 3
    write_npz(path, index_of(signals=[("x.y", "signals_0")]), t=np.arange(3.0),
              signals_0=trap)
    refused(path, "holds Python objects", "never loaded")
    pickled = tmp_path / "pickle.npz"
    pickled.write_bytes(pickle.dumps(Trap(sentinel)))
    refused(pickled, "not an admittance result file")
    assert not sentinel.exists()


# -- a damaged index, a newer format ----------------------------------------------------
def test_a_broken_json_index(tmp_path):
    path = write_npz(tmp_path / "broken.npz", b'{"format": "admittance-result-1", "signals": [',
                     t=np.arange(3.0))
    err = refused(path, "damaged index", "JSON", "save the result again")
    assert isinstance(err.__cause__, json.JSONDecodeError)


def test_an_index_that_is_not_utf8(tmp_path):
    path = write_npz(tmp_path / "latin.npz", b'{"format": "\xe9"}', t=np.arange(3.0))
    refused(path, "damaged index")


@pytest.mark.parametrize("change,reason", [
    (lambda ix: ix.pop("signals"), "'signals' is not a list of [name, entry] pairs"),
    (lambda ix: ix.__setitem__("states", [["robot"]]), "'states' is not a list"),
    (lambda ix: ix.__setitem__("events", {"a": 1}), "'events' is not a list"),
    (lambda ix: ix.__setitem__("meta", [1, 2]), "metadata 'meta' is not an object"),
    (lambda ix: ix.pop("meta"), "metadata 'meta' is not an object"),
])
def test_a_damaged_index_or_metadata(tmp_path, change, reason):
    index = index_of(signals=[("robot.q", "signals_0")])
    change(index)
    path = write_npz(tmp_path / "damaged.npz", index, t=np.arange(3.0),
                     signals_0=np.zeros((3, 2)))
    refused(path, "damaged index", reason)


def test_an_index_that_is_not_an_object(tmp_path):
    refused(write_npz(tmp_path / "list.npz", [1, 2, 3]), "damaged index", "not an object")


def test_an_entry_the_index_lists_but_the_archive_lacks(tmp_path):
    path = write_npz(tmp_path / "lacking.npz", index_of(signals=[("robot.q", "signals_7")]),
                     t=np.arange(3.0))
    refused(path, "is damaged", "signal 'robot.q'", "'signals_7'", "lacks")
    path = write_npz(tmp_path / "no_t.npz", index_of())
    refused(path, "is damaged", "'t'")


def test_a_non_numeric_array(tmp_path):
    path = write_npz(tmp_path / "text_array.npz", index_of(signals=[("robot.q", "signals_0")]),
                     t=np.arange(2.0), signals_0=np.array(["a", "b"]))
    refused(path, "signal 'robot.q'", "not numeric")


def test_a_file_of_a_newer_format(tmp_path):
    path = write_npz(tmp_path / "future.npz", index_of(fmt="admittance-result-2"),
                     t=np.arange(3.0))
    refused(path, "written by a newer format 'admittance-result-2'", FORMAT,
            "upgrade admittance")


def test_a_file_of_an_unknown_format_is_not_called_newer(tmp_path):
    path = write_npz(tmp_path / "zero.npz", index_of(fmt="admittance-result-0"),
                     t=np.arange(3.0))
    err = refused(path, "not an admittance result file", "'admittance-result-0'")
    assert "newer" not in str(err)


# -- inconsistent arrays ----------------------------------------------------------------
def test_signals_longer_than_t_are_refused(tmp_path):
    path = write_npz(tmp_path / "inconsistent.npz",
                     index_of(signals=[("robot.q", "signals_0")]),
                     t=np.linspace(0.0, 1.0, 5), signals_0=np.zeros((1001, 2)))
    refused(path, "inconsistent", "signal 'robot.q' has 1001 rows but t has 5 samples")


def test_states_shorter_than_t_and_scalar_signals_are_refused(tmp_path):
    path = write_npz(tmp_path / "states.npz", index_of(states=[("robot", "states_0")]),
                     t=np.arange(5.0), states_0=np.zeros((4, 2)))
    refused(path, "inconsistent", "state 'robot' has 4 rows but t has 5 samples")
    path = write_npz(tmp_path / "scalar.npz", index_of(signals=[("k.y", "signals_0")]),
                     t=np.arange(5.0), signals_0=np.float64(3.0))
    refused(path, "inconsistent", "signal 'k.y' has no rows")
    path = write_npz(tmp_path / "t2d.npz", index_of(), t=np.zeros((5, 2)))
    refused(path, "inconsistent", "t has shape (5, 2)")
    path = write_npz(tmp_path / "tc.npz", index_of(), t=np.zeros(5, dtype=complex))
    refused(path, "inconsistent", "t is not real numbers")
    path = write_npz(tmp_path / "events.npz", index_of(events=[("zoh", "events_0")]),
                     t=np.arange(5.0), events_0=np.zeros((2, 2)))
    refused(path, "inconsistent", "event 'zoh' has shape (2, 2)")


def test_an_inconsistent_result_is_not_saved(tmp_path):
    res = SimulationResult(np.linspace(0.0, 1.0, 5), {"robot.q": np.zeros((1001, 2))})
    with pytest.raises(ResultFileError, match=r"not written: signal 'robot.q' has 1001 rows"):
        res.save(tmp_path / "bad.npz")
    objects = SimulationResult(np.arange(2.0), {"x.y": np.array([None, {}], dtype=object)})
    with pytest.raises(ResultFileError, match="not numeric"):
        objects.save(tmp_path / "objects.npz")
    assert list(tmp_path.iterdir()) == []


# -- damaged archives ---------------------------------------------------------------------
def test_a_damaged_entry_is_refused(good):
    data = bytearray(good.read_bytes())
    with zipfile.ZipFile(io.BytesIO(bytes(data))) as z:
        offset = z.getinfo("signals_0.npy").header_offset
    # the local header's own name and extra-field lengths (its extra differs from the
    # central directory's: NumPy writes a zip64 field there)
    name_len, extra_len = struct.unpack("<HH", data[offset + 26:offset + 30])
    start = offset + 30 + name_len + extra_len
    for i in range(start + 10, start + 20):
        data[i] ^= 0xFF
    good.write_bytes(bytes(data))
    err = refused(good, "is damaged", "signals_0", "save the result again")
    assert err.__cause__ is not None


def test_the_error_pickles_with_its_path_and_reason(tmp_path):
    err = ResultFileError(tmp_path / "x.npz", "is empty (0 bytes)")
    back = pickle.loads(pickle.dumps(err))
    assert isinstance(back, ResultFileError)
    assert back.path == err.path and back.reason == err.reason and str(back) == str(err)


# -- random damage ------------------------------------------------------------------------
damage = st.one_of(
    st.tuples(st.just("truncate"), st.floats(0.0, 1.0, exclude_max=True)),
    st.tuples(st.just("corrupt"),
              st.lists(st.tuples(st.floats(0.0, 1.0, exclude_max=True),
                                 st.integers(1, 255)), min_size=1, max_size=8)),
)


@settings(derandomize=True, max_examples=30, deadline=None)
@given(damage)
def test_random_damage_loads_consistently_or_raises_result_file_error(how):
    data = bytearray(genuine_bytes())
    kind, what = how
    if kind == "truncate":
        data = data[:int(len(data) * what)]
    else:
        for where, flip in what:
            data[int(len(data) * where)] ^= flip
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "damaged.npz"
        path.write_bytes(bytes(data))
        try:
            res = load_result(path)
        except ResultFileError as exc:
            assert str(path) in str(exc)
            return
    n = len(res.t)
    assert res.t.ndim == 1
    for name in res:
        assert res[name].shape[0] == n
    for value in res.states.values():
        assert value.shape[0] == n
    for value in res.events.values():
        assert value.ndim == 1


def test_a_result_archive_that_lost_its_index_is_called_damaged(good, tmp_path):
    path = tmp_path / "no_index.npz"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(path, "w") as dst:
        for info in src.infolist():
            if info.filename != "index.npy":
                dst.writestr(info, src.read(info))
    err = refused(path, "is damaged", "not its 'index' entry")
    assert "not an admittance result file" not in str(err)
