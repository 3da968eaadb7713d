"""Teaching patterns from the CSV log of a real arm (docs/logs.md: format, filter, errors,
and the accuracies measured on logs made from the FMU).

:func:`read_log` reads a log of time, held commands and measured joint angles (joint
velocities, accelerations and motor torques optional), checks it (every problem at once,
naming the column and the line), filters and differentiates the angles and returns
:class:`~pycontrol.learning.patterns.TeachingPatterns`. A ``pycontrol run`` CSV
(:func:`pycontrol.experiment.runner._write_csv`) is a valid log.

* Where: the command of row k is held over ``[t_k, t_k+1)``; the samples determine the
  motion averaged over each hold, and since the servo law is linear in ``qd, qdd``,
  ``u_k`` is the inverse dynamics of that average. By default (``at="midpoint"``) pattern
  k is ``u_k`` with the smoothed motion at ``t_k + h/2``, where
  :mod:`pycontrol.control.teaching` takes its patterns on the plant; ``at="sample"``
  keeps the rows.
* The filter: a zero-phase Butterworth low-pass (:func:`scipy.signal.filtfilt`, order
  ``order`` at ``cutoff`` Hz), then central differences and cubic interpolation to the
  midpoints. A Butterworth rather than a Savitzky-Golay derivative: its cut-off is a
  frequency whatever the sample rate, its pass band is maximally flat and its stop band
  has no side lobes (the second derivative amplifies what passes near the cut-off).
  Raise ``cutoff`` for a fast motion on a clean log.
* The ends: ``filtfilt``'s odd extension is right in value and slope only, so estimates
  within ``edge`` seconds of either end (default ``3 / cutoff``) are marked invalid.
* Velocities and accelerations in the log are used as given (filtered with
  ``filter_given``, ignored with ``use_given=False``); a value logged at the hold
  instants is one end of the hold, not its middle, so for such logs prefer
  ``use_given=False``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pycontrol.errors import ContourError, did_you_mean
from pycontrol.learning.patterns import TeachingPatterns

DEFAULT_COLUMNS = {
    "t": "t[s]", "u1": "u1[rad]", "u2": "u2[rad]", "q1": "q1[rad]", "q2": "q2[rad]",
    "qd1": "qd1[rad/s]", "qd2": "qd2[rad/s]", "qdd1": "qdd1[rad/s2]", "qdd2": "qdd2[rad/s2]",
    "tau1": "tau1[N.m]", "tau2": "tau2[N.m]",
}
REQUIRED = ("t", "u1", "u2", "q1", "q2")
DEFAULT_CUTOFF = 10.0  # [Hz]
DEFAULT_ORDER = 4
DEFAULT_GAP = 5.0  # a step longer than this many median steps is a gap
DEFAULT_UNIFORM_RTOL = 1e-6
DEFAULT_SATURATION = 1e-6
MS_STEP = 0.1  # [s] a median step at least this long looks like milliseconds (a servo log below 10 Hz)

# quantity -> unit name -> factor to SI; the first name is the SI unit
UNITS = {
    "t": {"s": 1.0, "ms": 1e-3},
    "angle": {"rad": 1.0, "deg": math.pi / 180},
    "qd": {"rad/s": 1.0, "deg/s": math.pi / 180},
    "qdd": {"rad/s2": 1.0, "rad/s^2": 1.0, "deg/s2": math.pi / 180, "deg/s^2": math.pi / 180},
    "tau": {"N.m": 1.0, "Nm": 1.0, "N*m": 1.0, "mN.m": 1e-3},
}
_QUANTITY = {"t": "t", "u": "angle", "q": "angle", "qd": "qd", "qdd": "qdd", "tau": "tau"}
_MAX_LISTED = 3  # lines listed per problem


def unit_quantities() -> dict[str, str]:
    """Quantity a log's ``units`` may name -> its kind in :data:`UNITS` (``u``, ``q``: angle)."""
    return dict(_QUANTITY)


class LogError(ContourError):
    """A log file is unusable: every problem found, each with its column and line.

    Attributes: ``path`` (the file), ``problems`` (one string per problem)."""

    def __init__(self, path, problems):
        self.path, self.problems = str(path), list(problems)
        super().__init__(f"log {self.path}: {len(self.problems)} problem(s):\n  " + "\n  ".join(self.problems))


def _group(role: str) -> str:
    return role.rstrip("12")


def _split(header: str) -> tuple[str, str | None]:
    """``'q1[rad]'`` -> ``('q1', 'rad')``; no bracket -> unit None."""
    h = header.strip()
    if h.endswith("]") and "[" in h:
        i = h.index("[")
        return h[:i].strip(), h[i + 1:-1].strip()
    return h, None


def _where(line: int, header_line: int) -> str:
    return f"line {line} (data row {line - header_line})"


def _lines_text(lines: list[int], header_line: int) -> str:
    shown = ", ".join(_where(x, header_line) for x in lines[:_MAX_LISTED])
    return shown + (f" and {len(lines) - _MAX_LISTED} more" if len(lines) > _MAX_LISTED else "")


def read_log(path, *, columns: dict | None = None, units: dict | None = None, tau_max=None,
             cutoff: float = DEFAULT_CUTOFF, order: int = DEFAULT_ORDER, at: str = "midpoint",
             edge: float | None = None, use_given: bool = True, filter_given: bool = False,
             gap: float = DEFAULT_GAP,
             uniform_rtol: float = DEFAULT_UNIFORM_RTOL, saturation: float = DEFAULT_SATURATION,
             source: str | None = None) -> TeachingPatterns:
    """Teaching patterns from the CSV log of an arm (see the module docstring, docs/logs.md):
    :func:`read_samples`, then :func:`patterns_from_samples`.

    Parameters
    ----------
    path : str or Path
        The CSV file (:func:`read_samples`).
    columns, units, gap, uniform_rtol : dict, dict, float, float
        As in :func:`read_samples`.
    tau_max, cutoff, order, at, edge, use_given, filter_given, saturation, source
        As in :func:`patterns_from_samples`.

    Returns
    -------
    TeachingPatterns
        The patterns, ``valid`` False near the ends and where a joint saturated.

    Raises
    ------
    LogError
        Every problem of the file at once, each naming the column and the line.
    """
    samples = read_samples(path, columns=columns, units=units, gap=gap, uniform_rtol=uniform_rtol)
    return patterns_from_samples(samples, tau_max=tau_max, cutoff=cutoff, order=order, at=at, edge=edge,
                                 use_given=use_given, filter_given=filter_given, saturation=saturation,
                                 source=source)


@dataclass(frozen=True)
class LogSamples:
    """The samples of a log on a uniform grid, SI units, before any filtering.

    Attributes
    ----------
    path : Path
        The file.
    t : numpy.ndarray
        (N,) [s] sample times, uniform step ``h``.
    u : numpy.ndarray
        (N, 2) [rad] the command sent at ``t_k`` and held until ``t_k+1``.
    q : numpy.ndarray
        (N, 2) [rad] the measured joint angles.
    h : float
        [s] the time step.
    optional : dict
        Role (``qd1 qd2 qdd1 qdd2 tau1 tau2``) -> (N,) the logged column, for the roles
        the log has.
    resampled : bool
        True when uneven steps were resampled to the median step.
    """

    path: Path
    t: np.ndarray
    u: np.ndarray
    q: np.ndarray
    h: float
    optional: dict
    resampled: bool = False

    @property
    def tau(self) -> list:
        """Per joint the logged motor torque (N,) [N.m], or None where the log has none."""
        return [self.optional.get(f"tau{j}") for j in (1, 2)]

    def __len__(self) -> int:
        return len(self.t)

    def part(self, start: int, stop: int) -> "LogSamples":
        """Rows ``start:stop`` of the log (a held-out part)."""
        from dataclasses import replace

        return replace(self, t=self.t[start:stop], u=self.u[start:stop], q=self.q[start:stop],
                       optional={k: v[start:stop] for k, v in self.optional.items()})


def read_logs(paths, *, columns: dict | None = None, units: dict | None = None) -> list[LogSamples]:
    """The samples of several logs of one arm (:func:`read_samples` each), every file's
    problems reported at once.

    Parameters
    ----------
    paths : list of str or Path
        The CSV files.
    columns, units : dict, optional
        As in [read_samples][pycontrol.learning.logs.read_samples], the same for every log.

    Returns
    -------
    list of LogSamples
        One per file, in order.

    Raises
    ------
    LogError
        Every problem of every file (with several bad files, each line names its file).
    """
    out, errors = [], []
    for path in paths:
        try:
            out.append(read_samples(path, columns=columns, units=units))
        except LogError as exc:
            errors.append(exc)
    if len(errors) == 1:
        raise errors[0]
    if errors:
        raise LogError(", ".join(e.path for e in errors), [f"{e.path}: {p}" for e in errors for p in e.problems])
    return out


def read_samples(path, *, columns: dict | None = None, units: dict | None = None, gap: float = DEFAULT_GAP,
                 uniform_rtol: float = DEFAULT_UNIFORM_RTOL) -> LogSamples:
    """The samples of the CSV log of an arm, checked, in SI units, on a uniform grid.

    Parameters
    ----------
    path : str or Path
        The CSV file: one header line (lines before it starting with ``#`` and blank lines
        anywhere are skipped), comma-separated (``;`` or tab also recognized from the
        header), one row per sample, columns in any order, extra columns ignored.
    columns : dict, optional
        Role -> header name, overriding ``DEFAULT_COLUMNS``
        for those roles (roles ``t u1 u2 q1 q2`` required, ``qd1 qd2 qdd1 qdd2 tau1 tau2``
        optional, each joint on its own). Without an override a role also matches a header
        with the same name and another unit (``q1[deg]``), which is then checked against
        ``units``.
    units : dict, optional
        Quantity -> unit the log uses, to convert non-SI logs: quantities ``t`` (s, ms),
        ``u`` and ``q`` (rad, deg), ``qd`` (rad/s, deg/s), ``qdd`` (rad/s2, deg/s2), ``tau``
        (N.m, mN.m). A header unit other than SI is an error unless ``units`` names it; a
        header unit contradicting ``units`` is an error. Naming a quantity here also turns
        off the "looks like degrees / milliseconds" guesses for it.
    gap : float
        A time step longer than ``gap`` median steps is an error.
    uniform_rtol : float
        Steps within this relative distance of the median count as uniform; else the log
        is resampled to the median step.

    Returns
    -------
    LogSamples
        The samples.

    Raises
    ------
    LogError
        Every problem of the file at once (missing columns, non-numeric / NaN cells, time
        not increasing, gaps, units), each naming the column and the line.
    """
    from scipy import interpolate

    path = Path(path)
    problems: list[str] = []
    fail = lambda: LogError(path, problems)  # noqa: E731
    units = dict(units or {})
    for k, v in units.items():
        if k not in _QUANTITY:
            problems.append(f"units: unknown quantity {k!r}{did_you_mean(k, _QUANTITY)}; known: {', '.join(_QUANTITY)}")
        elif v not in UNITS[_QUANTITY[k]]:
            problems.append(f"units[{k!r}] = {v!r}: known units {', '.join(UNITS[_QUANTITY[k]])}")
    columns = dict(columns or {})
    for k in columns:
        if k not in DEFAULT_COLUMNS:
            problems.append(f"columns: unknown role {k!r}{did_you_mean(k, DEFAULT_COLUMNS)}; "
                            f"roles: {', '.join(DEFAULT_COLUMNS)}")
    if problems:
        raise fail()

    # --- the text -------------------------------------------------------------------------
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as e:
        raise LogError(path, [f"cannot read: {e.strerror or e}"]) from None
    except UnicodeDecodeError as e:
        raise LogError(path, [f"not a text file ({e.reason} at byte {e.start})"]) from None
    rows: list[tuple[int, list[str]]] = []
    header, header_line, sep = None, 0, ","
    for number, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s or (header is None and s.startswith("#")):
            continue
        if header is None:
            sep = next((c for c in (",", ";", "\t") if c in s), ",")
            header, header_line = [c.strip() for c in s.split(sep)], number
        else:
            rows.append((number, [c.strip() for c in s.split(sep)]))
    if header is None:
        raise LogError(path, ["no header line (the file is empty)"])
    width_bad = [n for n, cells in rows if len(cells) != len(header)]
    if width_bad:
        problems.append(f"{_lines_text(width_bad, header_line)}: not {len(header)} fields as in the header")
    if len(rows) < 4:
        problems.append(f"{len(rows)} data row(s): need at least 4")

    # --- which column is which ------------------------------------------------------------
    index: dict[str, int] = {}
    found_units: dict[str, str | None] = {}
    for role, default in DEFAULT_COLUMNS.items():
        wanted = columns.get(role, default)
        if wanted in header:
            index[role] = header.index(wanted)
        elif role not in columns:  # same name, another unit
            same = [i for i, h in enumerate(header) if _split(h)[0] == role]
            if same:
                index[role] = same[0]
        if role in index:
            found_units[role] = _split(header[index[role]])[1]
        elif role in REQUIRED or role in columns:
            problems.append(f"missing column {wanted!r}{did_you_mean(wanted, header)}; the file has: "
                            + ", ".join(repr(h) for h in header)
                            + f" (name it: --column {role}=HEADER, training.log_columns, or columns=)")

    # --- units of the headers -------------------------------------------------------------
    factor: dict[str, float] = {}
    for role, col in index.items():
        group = _group(role)
        quantity = _QUANTITY[group]
        header_unit, asked = found_units[role], units.get(group)
        si = next(iter(UNITS[quantity]))
        name = header[col]
        if header_unit is not None and header_unit not in UNITS[quantity]:
            problems.append(f"column {name!r}: unit {header_unit!r} is not one of {', '.join(UNITS[quantity])}")
            continue
        if header_unit is not None and asked is not None and UNITS[quantity][header_unit] != UNITS[quantity][asked]:
            problems.append(f"column {name!r}: the header says {header_unit!r}, units[{group!r}] says {asked!r}")
            continue
        unit = asked or header_unit or si
        if UNITS[quantity][unit] != 1.0 and asked is None:
            problems.append(f"column {name!r}: unit {unit!r}, not SI ({si!r}); convert the log or declare it: "
                            f"--units {group}={unit}, training.log_units, or units={{{group!r}: {unit!r}}}")
            continue
        factor[role] = UNITS[quantity][unit]
    angle_units = {found_units[r] or "rad" for r in ("u1", "u2", "q1", "q2") if r in index}
    if len({UNITS["angle"].get(u, u) for u in angle_units}) > 1 and not ("u" in units or "q" in units):
        problems.append("commands and angles in different units: " + ", ".join(
            f"{header[index[r]]!r}" for r in ("u1", "u2", "q1", "q2") if r in index))

    # --- the numbers ----------------------------------------------------------------------
    n = len(rows)
    data: dict[str, np.ndarray] = {}
    for role, col in index.items():
        values = np.full(n, np.nan)
        bad, nonfinite = [], []
        for k, (number, cells) in enumerate(rows):
            cell = cells[col] if col < len(cells) else ""
            try:
                values[k] = float(cell)
            except ValueError:
                bad.append((number, cell))
                continue
            if not math.isfinite(values[k]):
                nonfinite.append(number)
        name = header[col]
        if bad:
            problems.append(f"column {name!r}, {_lines_text([b[0] for b in bad], header_line)}: not a number "
                            f"({', '.join(repr(b[1]) for b in bad[:_MAX_LISTED])})")
        if nonfinite:
            problems.append(f"column {name!r}, {_lines_text(nonfinite, header_line)}: NaN or infinite")
        data[role] = values * factor.get(role, 1.0)
    lines = np.array([number for number, _ in rows])

    if "t" in data and n >= 2 and "t" in factor:
        t = data["t"]
        step = np.diff(t)
        ok = np.isfinite(step)
        back = np.flatnonzero(ok & (step <= 0))
        if back.size:
            problems.append(f"column {header[index['t']]!r}, {_lines_text(list(lines[back + 1]), header_line)}: "
                            "time not increasing")
        positive = step[ok & (step > 0)]
        if positive.size:
            median = float(np.median(positive))
            if median >= MS_STEP and "t" not in units:
                problems.append(f"column {header[index['t']]!r}: median time step {median:g} s looks like "
                                "milliseconds; if it is, say so: --units t=ms, training.log_units, or units={'t': 'ms'}")
            after_back = np.zeros_like(ok)
            after_back[1:] = step[:-1] <= 0  # the step back up after a step back is not a gap
            gaps = np.flatnonzero(ok & (step > gap * median) & ~after_back)
            if gaps.size:
                problems.append(f"column {header[index['t']]!r}, {_lines_text(list(lines[gaps + 1]), header_line)}: "
                                f"gap (time step up to {step[gaps].max():g} s, > {gap:g} x the median "
                                f"{median:g} s)")
    for group in ("u", "q"):
        if group in units:
            continue
        for j in (1, 2):
            role = f"{group}{j}"
            if role in data and role in factor:
                x = np.abs(data[role])
                big = np.flatnonzero(np.isfinite(x) & (x > 2 * math.pi))
                if big.size:
                    problems.append(f"column {header[index[role]]!r}, {_lines_text(list(lines[big]), header_line)}: "
                                    f"|value| up to {np.nanmax(x):g} > 2 pi: degrees? (--units {group}=deg, or "
                                    f"units={{{group!r}: 'deg'}})")
    if not ("u" in units and "q" in units):
        for j in (1, 2):
            if all(r in data and r in factor for r in (f"u{j}", f"q{j}")):
                u, q = data[f"u{j}"], data[f"q{j}"]
                m = np.isfinite(u) & np.isfinite(q)
                qq = float(np.dot(q[m], q[m]))
                if qq > 0:
                    ratio = float(np.dot(u[m], q[m])) / qq
                    for scale, what in ((180 / math.pi, "degrees while the angles are radians"),
                                        (math.pi / 180, "radians while the angles are degrees")):
                        if abs(ratio / scale - 1) < 0.1:
                            worst = int(np.nanargmax(np.abs(u - q)))
                            problems.append(f"column {header[index[f'u{j}']]!r}: the commands are {ratio:.4g} x "
                                            f"column {header[index[f'q{j}']]!r} (largest difference at "
                                            f"{_where(lines[worst], header_line)}): {what}?")
    if problems:
        raise fail()

    # --- a uniform grid -------------------------------------------------------------------
    t = data["t"]
    step = np.diff(t)
    h = float(np.median(step))
    resampled = bool(np.max(np.abs(step - h)) > uniform_rtol * h)
    if resampled:  # the median step, adjusted to end on the last sample when it nearly does
        count = int(round((t[-1] - t[0]) / h))
        if abs(count * h - (t[-1] - t[0])) <= uniform_rtol * h * max(count, 1):
            h = (t[-1] - t[0]) / count
        else:
            count = int(math.floor((t[-1] - t[0]) / h))
        grid = t[0] + h * np.arange(count + 1)
        held = np.clip(np.searchsorted(t, grid + 1e-6 * h, side="right") - 1, 0, n - 1)
        for role in list(data):
            if role == "t":
                continue
            if role.startswith("u"):
                data[role] = data[role][held]
            elif role.startswith("tau"):
                data[role] = np.interp(grid, t, data[role])
            else:
                data[role] = interpolate.CubicSpline(t, data[role])(grid)
        t = grid
    optional = {role: data[role] for role in ("qd1", "qd2", "qdd1", "qdd2", "tau1", "tau2") if role in data}
    return LogSamples(path=path, t=t, u=np.column_stack([data["u1"], data["u2"]]),
                      q=np.column_stack([data["q1"], data["q2"]]), h=h, optional=optional, resampled=resampled)


def patterns_from_samples(samples: LogSamples, *, tau_max=None, cutoff: float = DEFAULT_CUTOFF,
                          order: int = DEFAULT_ORDER, at: str = "midpoint", edge: float | None = None,
                          use_given: bool = True, filter_given: bool = False,
                          saturation: float = DEFAULT_SATURATION, source: str | None = None) -> TeachingPatterns:
    """Teaching patterns from a log's samples: the angles filtered and differentiated
    (see the module docstring).

    Parameters
    ----------
    samples : LogSamples
        From [read_samples][pycontrol.learning.logs.read_samples].
    tau_max : array_like, optional
        (2,) [N.m] torque limits: samples at ``(1 - saturation) tau_max`` or beyond are
        invalid for that joint; needs torque columns (without them nothing is marked).
    cutoff : float
        [Hz] the low-pass's cut-off (zero-phase Butterworth, see the module docstring).
    order : int
        The Butterworth order (applied twice by the forward-backward pass).
    at : str
        ``"midpoint"`` (default: pattern k at ``t_k + h/2`` with ``u_k``, N - 1 patterns)
        or ``"sample"`` (at the rows).
    edge : float, optional
        [s] estimates this close to the log's ends are invalid; default ``3 / cutoff``.
    use_given : bool
        Use logged velocities and accelerations (default); False: derive both from the
        angles even when the log has them.
    filter_given : bool
        Also low-pass logged velocities and accelerations (default: as given).
    saturation : float
        Relative margin of the saturation test.
    source : str, optional
        Text for ``TeachingPatterns.source``; default from the file and the filter.

    Returns
    -------
    TeachingPatterns
        The patterns.
    """
    from scipy import signal

    path, t, h, resampled = samples.path, samples.t, samples.h, samples.resampled
    if at not in ("midpoint", "sample"):
        raise LogError(path, [f"at = {at!r}: expected 'midpoint' or 'sample'"])
    if not (math.isfinite(cutoff) and cutoff > 0):
        raise LogError(path, [f"cutoff = {cutoff!r}: must be a positive frequency [Hz]"])
    data = {"u1": samples.u[:, 0], "u2": samples.u[:, 1], "q1": samples.q[:, 0], "q2": samples.q[:, 1],
            **samples.optional}
    n = len(t)
    fs = 1.0 / h
    if cutoff >= fs / 2:
        raise LogError(path, [f"cutoff = {cutoff:g} Hz: must be below half the sample rate ({fs / 2:g} Hz)"])
    edge = 3.0 / cutoff if edge is None else float(edge)
    b, a = signal.butter(order, cutoff / (fs / 2))
    padlen = min(n - 1, int(round(3 * fs / cutoff)))

    def low(x):
        return signal.filtfilt(b, a, x, axis=0, padtype="odd", padlen=padlen)

    def pair(prefix):
        return [data.get(f"{prefix}{j}") for j in (1, 2)]

    if not use_given:
        for role in ("qd1", "qd2", "qdd1", "qdd2"):
            data.pop(role, None)
    q_raw = np.column_stack(pair("q"))
    qf = low(q_raw)
    qd = np.empty_like(qf)
    qdd = np.empty_like(qf)
    given = []
    for j, (v, acc) in enumerate(zip(pair("qd"), pair("qdd"))):
        vf = None
        if v is not None:
            vf = low(v)
            qd[:, j] = vf if filter_given else v
            given.append(f"qd{j + 1}")
        else:
            qd[:, j] = np.gradient(qf[:, j], h, edge_order=2)
        if acc is not None:
            qdd[:, j] = low(acc) if filter_given else acc
            given.append(f"qdd{j + 1}")
        elif vf is not None:
            qdd[:, j] = np.gradient(vf, h, edge_order=2)
        else:
            x = qf[:, j]
            qdd[1:-1, j] = (x[2:] - 2 * x[1:-1] + x[:-2]) / h ** 2
            qdd[0, j], qdd[-1, j] = qdd[1, j], qdd[-2, j]
    u = np.column_stack(pair("u"))
    tau = pair("tau")

    valid = np.ones((n, 2), bool)
    note = ""
    if tau_max is not None:
        limit = np.broadcast_to(np.asarray(tau_max, float), (2,))
        for j in (0, 1):
            if tau[j] is not None:
                valid[:, j] &= np.abs(tau[j]) < (1 - saturation) * limit[j]
        if any(x is None for x in tau):
            note = "; no torque column for joint(s) " + ", ".join(str(j + 1) for j in (0, 1) if tau[j] is None) + \
                   ": saturation not checked there"
    else:
        note = "; saturation not checked (no tau_max)"

    if at == "midpoint":
        def mid(x, smooth):
            out = (x[:-1] + x[1:]) / 2
            if smooth and len(x) >= 4:
                out[1:-1] = (-x[:-3] + 9 * x[1:-2] + 9 * x[2:-1] - x[3:]) / 16
            return out
        raw_qd = [f"qd{j + 1}" in given and not filter_given for j in (0, 1)]
        raw_qdd = [f"qdd{j + 1}" in given and not filter_given for j in (0, 1)]
        t_out, q_out = t[:-1] + h / 2, mid(qf, True)
        qd_out = np.column_stack([mid(qd[:, j], not raw_qd[j]) for j in (0, 1)])
        qdd_out = np.column_stack([mid(qdd[:, j], not raw_qdd[j]) for j in (0, 1)])
        u_out, valid = u[:-1], valid[:-1] & valid[1:]
    else:
        t_out, q_out, qd_out, qdd_out, u_out = t, qf, qd, qdd, u
    inside = (t_out - t[0] >= edge) & (t[-1] - t_out >= edge)
    valid = valid & inside[:, None]
    if source is None:
        source = (f"log {path.name}: {n} samples at {h:g} s{' (resampled)' if resampled else ''}, "
                  f"Butterworth {order} at {cutoff:g} Hz zero-phase, {at}s"
                  + (f", given {' '.join(given)}" if given else "") + note)
    return TeachingPatterns(t=t_out, q=q_out, qd=qd_out, qdd=qdd_out, u=u_out, valid=valid, source=source)
