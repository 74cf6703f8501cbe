"""kairos from Python: run and check scenarios, results as Python objects and numpy arrays.

See docs/python.md for the walk-through. Nothing is written to disk unless asked
(``Run.write``); the GIL is released while the simulator runs.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from typing import Any, Callable, Dict, Mapping, Optional, Sequence, Union

from . import _kairos

__all__ = [
    "Run",
    "Scenario",
    "ScenarioError",
    "SimulationError",
    "check",
    "run",
    "sweep",
    "__version__",
]

__version__ = _kairos.version()


class ScenarioError(Exception):
    """Bad input: the CLI's located diagnostic (exit code 2 there), field by field."""

    def __init__(self, d: Mapping[str, Any]):
        super().__init__(d.get("text") or d.get("message"))
        self.path: Optional[str] = d.get("path")
        self.line: Optional[int] = d.get("line")
        self.column: Optional[int] = d.get("column")
        self.key: Optional[str] = d.get("key")
        self.message: str = d.get("message", "")


class SimulationError(Exception):
    """The simulation (or writing its files) failed (exit code 1 in the CLI)."""


class Scenario:
    """A scenario given as TOML text; relative paths in it (a URDF) are resolved against
    ``base_dir``."""

    def __init__(self, text: str, path: str):
        self.text = text
        self.path = path

    @classmethod
    def from_toml(cls, text: str, base_dir: Union[str, os.PathLike] = ".") -> "Scenario":
        return cls(text, os.path.join(os.fspath(base_dir), "scenario.toml"))


def _toml_value(v: Any) -> str:
    """A Python value as the TOML value of a ``--set key=value`` override."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string: the same escapes as JSON
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot pass {type(v).__name__} as a scenario value: {v!r}")


def _sets(set: Optional[Mapping[str, Any]]) -> list:
    return [f"{k}={_toml_value(v)}" for k, v in (set or {}).items()]


def _source(scenario: Union[str, os.PathLike, Scenario]):
    if isinstance(scenario, Scenario):
        return scenario.path, scenario.text
    return os.fspath(scenario), None


def _unwrap(outcome):
    kind, value = outcome
    if kind == "ok":
        return value
    if kind == "scenario":
        raise ScenarioError(value)
    if kind == "value":
        raise ValueError(value)
    if kind == "controller":
        # A Python controller failed: the message names the loop and the simulated time; the
        # exception it raised (if it raised) is the cause.
        message, cause = value
        if cause is not None:
            raise SimulationError(message) from cause
        raise SimulationError(message)
    raise SimulationError(value)


Controller = Callable[[float, Any, Any, Dict[str, Any]], Any]


def _controllers(controllers: Optional[Mapping[str, Controller]]) -> list:
    """``controllers`` as (loop name, function) pairs, each checked callable."""
    if controllers is None:
        return []
    if not isinstance(controllers, Mapping):
        raise TypeError(f"controllers must be a dict of loop name -> function, not {type(controllers).__name__}")
    pairs = []
    for name, fn in controllers.items():
        if not isinstance(name, str):
            raise TypeError(f"controllers: a key must be a loop name (str), not {type(name).__name__}: {name!r}")
        if not callable(fn):
            raise TypeError(f"controllers[{name!r}] must be callable as fn(t, y, r, state) -> u, not {type(fn).__name__}")
        pairs.append((name, fn))
    return pairs


def check(scenario: Union[str, os.PathLike, Scenario], set: Optional[Mapping[str, Any]] = None) -> Dict[str, Any]:
    """The resolved scenario (every default filled in) as a dict; raises ``ScenarioError``."""
    path, text = _source(scenario)
    return json.loads(_unwrap(_kairos.check(path, text, _sets(set))))


def _column(values: Sequence[str]):
    """A CSV column as a numpy array: int64 if every cell is an integer, float64 if every
    cell is a number (empty cells are NaN), else str."""
    import numpy as np

    try:
        if all(v and (v.lstrip("-").isdigit()) for v in values):
            return np.array([int(v) for v in values], dtype=np.int64)
    except ValueError:
        pass
    try:
        return np.array([float(v) if v != "" else math.nan for v in values], dtype=np.float64)
    except ValueError:
        return np.array(values, dtype=str)


class Run:
    """The result of one run: ``summary`` (dict), ``headline`` (str), ``files`` (name ->
    bytes, exactly the CLI's files but the plots), ``table(name)``, ``write(dir)``."""

    def __init__(self, source, sets, summary: str, files, headline: str):
        self._source = source
        self._sets = sets
        self.summary: Dict[str, Any] = json.loads(summary)
        self.files: Dict[str, bytes] = {n: bytes(b) for n, b in files}
        self.headline = headline

    def _csv_name(self, name: str) -> str:
        if name.startswith("schedule:"):
            return f"schedule_{name[len('schedule:'):]}.csv"
        return f"{name}.csv"

    def table(self, name: str) -> Dict[str, Any]:
        """``"trace"``, ``"samples"``, ``"packets"``, ``"loops"`` or ``"schedule:<node>"``: a
        dict of column name -> 1-D numpy array, the CSV's columns and values."""
        file = self._csv_name(name)
        if file not in self.files:
            have = sorted(n[:-4] for n in self.files if n.endswith(".csv"))
            raise KeyError(f"this run has no {file}; its tables: {', '.join(have)}")
        rows = list(csv.reader(io.StringIO(self.files[file].decode("utf-8"))))
        head, body = rows[0], rows[1:]
        cols = list(zip(*body)) if body else [() for _ in head]
        return {h: _column(list(c)) for h, c in zip(head, cols)}

    def to_pandas(self, name: str):
        """``table(name)`` as a pandas DataFrame (pandas must be installed)."""
        import pandas as pd

        return pd.DataFrame(self.table(name))

    def write(self, directory: Union[str, os.PathLike], force: bool = False, plots: bool = True,
              plot_format: str = "svg") -> str:
        """Writes the CLI's output directory (files, plots, manifest), atomically and under the
        CLI's data-safety rules (``force`` replaces only a directory kairos wrote)."""
        path, text = self._source
        files = list(self.files.items())
        return _unwrap(_kairos.write(path, text, self._sets, os.fspath(directory), force, files,
                                     plots, plot_format))


def run(scenario: Union[str, os.PathLike, Scenario], *, seed: Optional[int] = None,
        set: Optional[Mapping[str, Any]] = None,
        controllers: Optional[Mapping[str, Controller]] = None) -> Run:
    """Runs once (in memory); raises ``ScenarioError`` on bad input, ``SimulationError``
    when the simulation fails.

    ``controllers`` maps the name of each loop whose controller is ``kind = "python"`` to a
    function ``fn(t, y, r, state) -> u``, called where and when a built-in controller would
    compute: ``t`` the simulated time (s), ``y`` and ``r`` float64 numpy arrays (one entry per
    plant output), ``state`` a dict kept for the loop across the run's calls (empty at the
    first); ``u`` one number per plant input (a numpy array, list, tuple, or a float when the
    plant has one input). An exception in ``fn`` stops the run with ``SimulationError`` (loop
    name and simulated time in the message, the exception as ``__cause__``); so does a return
    value of the wrong length, not numeric or not finite. A python loop without a function is
    a ``ScenarioError`` at its ``loops.<i>.controller.kind``; a name that is no python loop a
    ``ValueError``; a function that is not callable a ``TypeError``. See docs/python.md."""
    source = _source(scenario)
    sets = _sets(set)
    laws = _controllers(controllers)
    summary, files, headline = _unwrap(_kairos.run(source[0], source[1], sets, seed, laws))
    return Run(source, sets, summary, files, headline)


class SweepRows(list):
    """The aggregate rows of a sweep (one dict per grid point and metric, the columns of
    ``aggregate.csv`` with numbers as numbers); ``aggregate`` is ``aggregate.json`` as a dict,
    ``dir`` the directory written (``None`` without ``out``)."""

    aggregate: Dict[str, Any]
    dir: Optional[str]

    def to_pandas(self):
        import pandas as pd

        return pd.DataFrame(list(self))


def _cell(v: str):
    if v == "":
        return None
    try:
        return int(v)
    except ValueError:
        pass
    try:
        return float(v)
    except ValueError:
        return v


def sweep(scenario: Union[str, os.PathLike], *, runs: int, grid: Optional[Mapping[str, Sequence[Any]]] = None,
          seed: Optional[int] = None, jobs: Optional[int] = None,
          out: Optional[Union[str, os.PathLike]] = None, force: bool = False,
          set: Optional[Mapping[str, Any]] = None) -> SweepRows:
    """``kairos sweep``: seeded replications over a grid, the same numbers as the CLI for the
    same arguments whatever ``jobs``. ``grid`` maps a dotted key to its values. Writes the
    sweep directory only with ``out``."""
    g = [f"{k}=" + ",".join(_grid_value(x) for x in vs) for k, vs in (grid or {}).items()]
    csv_text, agg, d = _unwrap(_kairos.sweep(os.fspath(scenario), _sets(set), g, runs, seed, jobs,
                                             None if out is None else os.fspath(out), force))
    rows = SweepRows({k: _cell(v) for k, v in r.items()} for r in csv.DictReader(io.StringIO(csv_text)))
    rows.aggregate = json.loads(agg)
    rows.dir = d
    return rows


def _grid_value(v: Any) -> str:
    """A grid value as ``--grid`` writes it (strings bare, as on the command line)."""
    return v if isinstance(v, str) else _toml_value(v)
