"""Random vibration from a PSD table: the synthesised motion has the specified PSD in every
octave band and its RMS, bad tables are refused naming the field, the seed fixes the motion."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import welch

from trajectories import SpecError, Trajectory, parse_spec
from trajectories.spec import STANDARD_GRAVITY, TONES_PER_OCTAVE

#: A shaped table: +3 dB/oct from 20 to 80 Hz, flat to 350 Hz, -6 dB/oct to 1000 Hz.
TABLE = ((20.0, 1.0), (80.0, 4.0), (350.0, 4.0), (1000.0, 4.0 * (350.0 / 1000.0) ** 2))
#: ``quantity`` -> PSD key, its levels for ``TABLE``'s shape, the factor to SI.
QUANTITIES = {
    "angular": ("psd_rad2_per_s4_per_hz", 1.0, 1.0),
    "linear": ("psd_g2_per_hz", 0.01, STANDARD_GRAVITY**2),
}
AXIS = [1.0, 2.0, 2.0]
DURATION_S = 42.0
FS_HZ = 2560.0
#: The record analysed: the steady part of the envelope.
T0_S, T_REC_S = 1.0, 40.0


def _spec(quantity: str, overlay: bool = False, seed: int = 3, table=None, **extra) -> dict:
    key, scale, _ = QUANTITIES[quantity]
    vib = {
        "kind": "random_vibration",
        "quantity": quantity,
        "axis": AXIS,
        "duration_s": DURATION_S,
        key: [[f, level * scale] for f, level in (table or TABLE)],
        "seed": seed,
        **extra,
    }
    if overlay:
        return {"earth": "flat", "segment": [{"kind": "hold", "duration_s": DURATION_S}], "overlay": [vib]}
    return {"earth": "flat", "segment": [vib]}


def _record(traj: Trajectory, quantity: str) -> np.ndarray:
    """The acceleration along the axis on a fine grid: ``omega_dot_ib_b`` (angular) or the
    specific force (linear, its constant gravity part removed)."""
    t = T0_S + np.arange(round(T_REC_S * FS_HZ)) / FS_HZ
    axis = np.array(AXIS) / np.linalg.norm(AXIS)
    out = []
    for chunk in np.array_split(t, 40):
        tr = traj.evaluate(chunk, omega_order=1)
        out.append((tr.omega[1] if quantity == "angular" else tr.f_b) @ axis)
    x = np.concatenate(out)
    return x - x.mean()


def _table_si(quantity: str, table=TABLE) -> tuple[np.ndarray, np.ndarray]:
    _, scale, to_si = QUANTITIES[quantity]
    fb, sb = np.array(table).T
    return fb, sb * scale * to_si


def _octave_errors(x: np.ndarray, fb: np.ndarray, sb: np.ndarray) -> list[float]:
    """Relative error of the Welch PSD averaged over each octave band from the first
    breakpoint (the last band ends at the last breakpoint) against the table interpolated
    log-log."""
    f, p = welch(x, FS_HZ, nperseg=round(4 * FS_HZ))
    errors = []
    lo = fb[0]
    while lo < fb[-1] * (1.0 - 1e-9):
        hi = min(2.0 * lo, fb[-1])
        sel = (f >= lo) & (f < hi)
        expected = np.exp(np.interp(np.log(f[sel]), np.log(fb), np.log(sb)))
        errors.append(float(p[sel].mean() / expected.mean() - 1.0))
        lo = hi
    return errors


def _mean_square(fb: np.ndarray, sb: np.ndarray) -> float:
    """``int S df`` of the table: ``S_i f_i / (m + 1) ((f_(i+1) / f_i)^(m + 1) - 1)`` per segment."""
    total = 0.0
    for (f1, s1), (f2, s2) in zip(zip(fb[:-1], sb[:-1], strict=True), zip(fb[1:], sb[1:], strict=True), strict=True):
        m = math.log(s2 / s1) / math.log(f2 / f1)
        total += s1 * f1 * (math.log(f2 / f1) if abs(m + 1.0) < 1e-12 else ((f2 / f1) ** (m + 1.0) - 1.0) / (m + 1.0))
    return total


@pytest.mark.parametrize("quantity,overlay", [("angular", False), ("linear", True)])
def test_psd_table_is_realised_in_every_octave(quantity, overlay):
    """Welch estimate of the synthesised acceleration within 10% of the table in every
    octave band; RMS equal to the table's ``sqrt(int S df)`` within 3%."""
    traj = Trajectory(parse_spec(_spec(quantity, overlay), "vib.toml"))
    x = _record(traj, quantity)
    fb, sb = _table_si(quantity)
    errors = _octave_errors(x, fb, sb)
    assert len(errors) == 6 and max(abs(e) for e in errors) < 0.10, errors
    assert math.sqrt(np.mean(x**2)) == pytest.approx(math.sqrt(_mean_square(fb, sb)), rel=0.03)


def test_tones_fill_every_octave_and_follow_the_seed():
    """By default every octave of the band has ``TONES_PER_OCTAVE`` tones; the same seed gives
    the same motion, another seed another one with the same spectrum."""
    spec = parse_spec(_spec("angular"), "vib.toml")
    f = Trajectory(spec).program.rotations[0].tone_f
    edges = 20.0 * 2.0 ** np.arange(6)
    assert len(f) == math.ceil(TONES_PER_OCTAVE * math.log2(1000.0 / 20.0)) and 20.0 <= f.min() < f.max() < 1000.0
    assert np.all(np.abs(np.histogram(f, edges)[0] - TONES_PER_OCTAVE) <= 1)
    t = np.linspace(1.0, 2.0, 501)
    a = Trajectory(spec).evaluate(t, 1).omega[1]
    assert np.array_equal(a, Trajectory(parse_spec(_spec("angular"), "again.toml")).evaluate(t, 1).omega[1])
    b = Trajectory(parse_spec(_spec("angular", seed=4), "vib.toml")).evaluate(t, 1).omega[1]
    assert abs(np.corrcoef(a[:, 0], b[:, 0])[0, 1]) < 0.3
    assert np.std(b) == pytest.approx(np.std(a), rel=0.3)


def test_flat_random_angular_vibration_realises_its_psd():
    """The flat-band form is a two-breakpoint table on equal-width bins: its PSD too is met."""
    seg = {
        "kind": "random_angular_vibration",
        "axis": AXIS,
        "duration_s": DURATION_S,
        "f_min_hz": 20.0,
        "f_max_hz": 160.0,
        "accel_psd_rad2_per_s4_per_hz": 2.0,
        "n_tones": 400,
        "seed": 5,
    }
    x = _record(Trajectory(parse_spec({"earth": "flat", "segment": [seg]}, "flat.toml")), "angular")
    fb, sb = np.array([20.0, 160.0]), np.array([2.0, 2.0])
    errors = _octave_errors(x, fb, sb)
    assert len(errors) == 3 and max(abs(e) for e in errors) < 0.10, errors
    assert math.sqrt(np.mean(x**2)) == pytest.approx(math.sqrt(2.0 * 140.0), rel=0.03)


_WHERE = r"^vib.toml overlay 1 \(random_vibration\): "
BAD = [
    (
        {"table": ((20.0, 1.0), (20.0, 2.0))},
        r"field 'psd_g2_per_hz\[1\]\[0\]' = 20.0 is invalid: breakpoint frequencies",
    ),
    (
        {"table": ((20.0, 1.0), (80.0, 2.0), (50.0, 1.0))},
        r"field 'psd_g2_per_hz\[2\]\[0\]' = 50.0 is invalid: breakpoint frequencies must increase strictly "
        r"\(the previous breakpoint is at 80 Hz\)$",
    ),
    (
        {"table": ((20.0, 1.0), (80.0, 0.0))},
        r"field 'psd_g2_per_hz\[1\]\[1\]' = 0.0 is invalid: allowed range is \(0, ",
    ),
    (
        {"table": ((20.0, 1.0), (80.0, -1.0))},
        r"field 'psd_g2_per_hz\[1\]\[1\]' = -0.01 is invalid: allowed range is \(0, ",
    ),
    (
        {"table": ((20.0, 1.0), (6000.0, 1.0))},
        r"field 'psd_g2_per_hz\[1\]\[0\]' = 6000.0 is invalid: allowed range is \(0, 5000\]$",
    ),
    ({"table": ((0.0, 1.0), (80.0, 1.0))}, r"field 'psd_g2_per_hz\[0\]\[0\]' = 0.0 is invalid: allowed range is \(0, "),
    (
        {"table": ((20.0, 1.0),)},
        r"field 'psd_g2_per_hz' = \[\[20.0, 0.01\]\] is invalid: expected a list of at least 2",
    ),
    ({"table": ((20.0, math.nan), (80.0, 1.0))}, r"field 'psd_g2_per_hz\[0\]\[1\]' = nan is invalid: must be finite"),
    (
        {"psd_g2_per_hz": [[20.0, 0.01], [80.0]]},
        r"field 'psd_g2_per_hz\[1\]' = \[80.0\] is invalid: expected a breakpoint",
    ),
    ({"psd_g2_per_hz": 0.01}, r"field 'psd_g2_per_hz' = 0.01 is invalid: expected a list of at least 2 breakpoints"),
    ({"quantity": "shock"}, r"field 'quantity' = 'shock' is invalid: must be one of \('angular', 'linear'\)$"),
    (
        {"psd_rad2_per_s4_per_hz": [[20.0, 1.0], [80.0, 1.0]]},
        r"field 'psd_rad2_per_s4_per_hz' = \[\[20.0, 1.0\], \[80.0, 1.0\]\] is invalid: applies to quantity = "
        r"'angular'; quantity = 'linear' takes psd_g2_per_hz$",
    ),
    ({"psd_g2_per_hz": None}, r"missing required field 'psd_g2_per_hz' \(quantity = 'linear': PSD breakpoints"),
    ({"n_tones": 0}, r"field 'n_tones' = 0 is invalid: allowed range is \[1, 5000\]$"),
    ({"ramp_s": 30.0}, r"field 'ramp_s' = 30.0 is invalid: must be <= duration_s / 2 = 21.0$"),
]


@pytest.mark.parametrize("change,message", BAD)
def test_bad_tables_are_refused(change, message):
    change = dict(change)
    data = _spec("linear", overlay=True, table=change.pop("table", None))
    vib = data["overlay"][0]
    for key, value in change.items():
        if value is None:
            del vib[key]
        else:
            vib[key] = value
    with pytest.raises(SpecError, match=_WHERE + message):
        parse_spec(data, "vib.toml")
