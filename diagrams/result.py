"""The result of a simulation: time, every logged signal by name, states, events, metadata."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["SimulationResult", "atomic_path", "load_result"]

_FORMAT = "admittance-result-1"


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it into place.

    A reader never sees a half-written file, and on error the temporary is
    removed and any old file at ``path`` is left as it was.  The file gets
    the permissions a plain ``open`` would give (the umask applies).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> target = pathlib.Path(tempfile.mkdtemp()) / "notes.txt"
    >>> with atomic_path(target) as tmp:
    ...     _ = tmp.write_text("done")
    >>> target.read_text()
    'done'
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix="." + path.name, suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    umask = os.umask(0)
    os.umask(umask)
    try:
        os.chmod(tmp, 0o666 & ~umask)
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


class SimulationResult(Mapping):
    """Time histories of a simulation, indexed by signal name.

    ``result["robot.q"]`` is an array of shape ``(len(result.t), *port_shape)``.
    The mapping holds every output port (``"block.port"``), exported outputs
    of (sub)diagrams (``"sub.port"``) and the inputs of sink blocks
    (``"logger.u"``).

    Attributes
    ----------
    t : numpy.ndarray
        Sample times, shape ``(N,)``.
    states : dict
        ``block name -> (N, *state_shape)`` continuous states, and
        ``"<block>:discrete"`` for discrete states.
    events : dict
        ``block name -> times`` at which the block's ``update`` ran.
    meta : dict
        Solver, step, tolerances, package version, wall time, status, ...
    """

    def __init__(self, t: np.ndarray, signals: Mapping[str, np.ndarray],
                 states: Mapping[str, np.ndarray] | None = None,
                 events: Mapping[str, np.ndarray] | None = None,
                 meta: Mapping[str, Any] | None = None):
        self.t = np.asarray(t, dtype=float)
        self._signals = dict(signals)
        self.states = dict(states or {})
        self.events = {k: np.asarray(v, dtype=float) for k, v in (events or {}).items()}
        self.meta = dict(meta or {})

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self._signals[name]
        except KeyError:
            close = [k for k in self._signals if name.split(".")[0] in k][:8]
            hint = f"; similar: {', '.join(close)}" if close else ""
            raise KeyError(f"no signal '{name}' in the result{hint}") from None

    def __iter__(self) -> Iterator[str]:
        return iter(self._signals)

    def __len__(self) -> int:
        return len(self._signals)

    def at(self, name: str, time: float) -> np.ndarray:
        """The logged value of a signal at the sample nearest to ``time``."""
        return self[name][int(np.argmin(np.abs(self.t - time)))]

    def __repr__(self) -> str:
        span = f"t = {self.t[0]:g} .. {self.t[-1]:g} s" if len(self.t) else "empty"
        return (f"<SimulationResult {span}, {len(self.t)} samples, {len(self)} signals, "
                f"solver {self.meta.get('solver')}>")

    # -- files --------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> Path:
        """Write the result to one ``.npz`` file (arrays + JSON metadata), atomically.

        The file is written under a temporary name in the same folder and
        renamed into place, so a reader never sees a half-written file.
        """
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_suffix(path.suffix + ".npz") if path.suffix else \
                path.with_suffix(".npz")
        arrays: dict[str, np.ndarray] = {"t": self.t}
        index = {"format": _FORMAT, "signals": [], "states": [], "events": [],
                 "meta": _jsonable(self.meta)}
        for kind, table in (("signals", self._signals), ("states", self.states),
                            ("events", self.events)):
            for i, (name, value) in enumerate(table.items()):
                key = f"{kind}_{i}"
                arrays[key] = np.asarray(value)
                index[kind].append([name, key])
        arrays["index"] = np.frombuffer(json.dumps(index).encode(), dtype=np.uint8)
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)
            f.flush()
            os.fsync(f.fileno())
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> SimulationResult:
        """Read a file written by :meth:`save` (no pickles are loaded)."""
        with np.load(path, allow_pickle=False) as data:
            index = json.loads(bytes(data["index"]).decode())
            if index.get("format") != _FORMAT:
                raise ValueError(f"{path}: not an admittance result file "
                                 f"(format {index.get('format')!r})")
            tables = {kind: {name: data[key] for name, key in index[kind]}
                      for kind in ("signals", "states", "events")}
            return cls(data["t"], tables["signals"], tables["states"], tables["events"],
                       index["meta"])

    def plot(self, signals: Iterable[str] | str | None = None, **kwargs: Any) -> Any:
        """Plot signals against time; see :func:`admittance.diagrams.plot_signals`."""
        from .plotting import plot_signals

        return plot_signals(self, signals, **kwargs)


def load_result(path: str | os.PathLike) -> SimulationResult:
    """Load a result saved with :meth:`SimulationResult.save`."""
    return SimulationResult.load(path)


def _jsonable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return repr(value)
