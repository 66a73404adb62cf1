"""Hysteresis identification of an RDEA from tensile tests: Table 3.7 of the thesis (sec. 3.2.2).

Five configurations of the SU model with Maxwell-Lion hysteresis (3.68)-(3.72) are fitted on
the calibration half of the tests and scored on all of them:

==============  =  =  ==================================  ==========================
name            J  L  hysteresis parameters               calibration data
==============  =  =  ==================================  ==========================
Maxwell-Lion    1  1  k_p, eta_p, k_v, eta_v, eta_v0 (5)   calibration half
Lion            1  0  k_p, eta_p (2)                       calibration half
Visco LF        0  1  k_v, eta_v, eta_v0 (3)               calibration half, lowest frequency
Visco HF        0  1  k_v, eta_v, eta_v0 (3)               calibration half, highest frequency
Visco           0  1  k_v, eta_v, eta_v0 (3)               calibration half
==============  =  =  ==================================  ==========================

The Yeoh coefficients C_10, C_20, C_30 are fitted with each configuration, as Table 3.6 lists
them per column. The measured stress is sigma_1 = F lambda_1 / (pi (R_o^2 - R_i^2)) (3.73).

Method: variable projection. The stress (3.72) is linear in (C_10, C_20, C_30, k_p, k_v,
eta_v0) once the branches' relaxation constants a_p = k_p / eta_p and a_v = k_v / eta_v fix
the internal states (:func:`tplat_sensing.models.rdea.branch_states`). For each (a_p, a_v) a
bounded linear least-squares problem (k, eta_v0 >= 0: thermodynamic consistency, (3.71))
gives the rest; an outer search over log a_p, log a_v (a grid, then a local refinement)
minimises the residual. The thesis filtered and decimated to about 33 samples per cycle so
that slow and fast tests weigh alike; here every sample is used and each test is weighted by
1 / sqrt(its sample count), which does the same without filtering. The RMS reported is that
weighted RMS: each test counts equally.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from tplat_sensing.models.rdea import MaxwellLion, branch_states, su_invariant, su_stress

F64 = NDArray[np.float64]

#: Table 3.5, the default specimen when the data carry no specimen.yaml
DEFAULT_SPECIMEN = {"L_1": 68e-3, "L_3": 48e-6, "R_o": 1.54e-3, "R_i": 0.0, "alpha_e": 0.74, "eta_b": 0.72,
                    "eps_r": 2.8, "eps_0": 8.85e-12}  # fmt: skip
#: rows per test in the fits (the states are integrated at the full rate; the rows are every k-th sample)
FIT_ROWS_PER_TEST = 4000
COLUMNS = ("experiment", "frequency_hz", "calibration", "t_s", "l1_m", "force_n", "voltage_v")


class TensileDataError(ValueError):
    """The tensile data cannot be used (exit status 1 in the CLI)."""

    exit_status = 1


@dataclass(frozen=True)
class Configuration:
    name: str
    J: int  # Lion branches
    L: int  # Maxwell branches (with the parallel dashpot eta_v0)
    data: str  # "calibration", "calibration-low", "calibration-high"

    @property
    def n_params(self) -> int:
        return 2 * self.J + 3 * self.L


CONFIGURATIONS = (
    Configuration("Maxwell-Lion", 1, 1, "calibration"),
    Configuration("Lion", 1, 0, "calibration"),
    Configuration("Visco LF", 0, 1, "calibration-low"),
    Configuration("Visco HF", 0, 1, "calibration-high"),
    Configuration("Visco", 0, 1, "calibration"),
)
#: Table 3.7 as printed: RMS over the complete data set [kPa]
THESIS_RMS_KPA = {"Maxwell-Lion": 4.24, "Lion": 4.38, "Visco LF": 71.77, "Visco HF": 5.22, "Visco": 5.12}


@dataclass
class Test:
    """One tensile test, normalised by (3.73)."""

    name: str
    frequency_hz: float
    calibration: bool
    t: F64
    lam: F64  # lambda_1
    lam_dot: F64
    voltage: F64
    sigma: F64  # measured sigma_1 [Pa]


def load_tests(path: str | Path) -> tuple[list[Test], dict[str, Any]]:
    """Read ``tensile.csv`` (and ``specimen.yaml`` beside it) from a directory or a CSV path."""
    path = Path(path)
    csv_path = path / "tensile.csv" if path.is_dir() else path
    if not csv_path.is_file():
        err = TensileDataError(f"{csv_path}: no such file (a directory with tensile.csv, or a CSV file)")
        err.exit_status = 2  # a wrong path is a usage error, not bad data
        raise err
    meta: dict[str, Any] = {}
    spec_path = csv_path.with_name("specimen.yaml")
    if spec_path.is_file():
        meta = yaml.safe_load(spec_path.read_text()) or {}
        if not isinstance(meta, dict):
            raise TensileDataError(f"{spec_path}: not a mapping")
    spec = {**DEFAULT_SPECIMEN, **(meta.get("specimen") or {})}
    for k, v in spec.items():
        if not (isinstance(v, int | float) and math.isfinite(v) and (v > 0 or k == "R_i")):
            raise TensileDataError(f"{spec_path}: specimen.{k} = {v!r} is not a positive number")
    rows: dict[str, list[list[float]]] = {}
    info: dict[str, tuple[float, bool]] = {}
    with open(csv_path, newline="") as fh:
        reader = csv.DictReader(fh)
        missing = [c for c in COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise TensileDataError(f"{csv_path}: missing columns {', '.join(missing)} (need {','.join(COLUMNS)})")
        for line, r in enumerate(reader, start=2):
            try:
                vals = [float(r[c]) for c in ("t_s", "l1_m", "force_n", "voltage_v")]
                freq, cal = float(r["frequency_hz"]), bool(int(r["calibration"]))
            except (TypeError, ValueError):
                raise TensileDataError(f"{csv_path}:{line}: not a number") from None
            if not all(math.isfinite(x) for x in (*vals, freq)) or vals[1] <= 0 or freq <= 0:
                raise TensileDataError(f"{csv_path}:{line}: non-finite value, or length/frequency not positive")
            rows.setdefault(r["experiment"], []).append(vals)
            info[r["experiment"]] = (freq, cal)
    area = math.pi * (spec["R_o"] ** 2 - spec["R_i"] ** 2)
    tests = []
    for name, data in rows.items():
        a = np.asarray(data)
        if len(a) < 10 or np.any(np.diff(a[:, 0]) <= 0):
            raise TensileDataError(f"{csv_path}: test {name!r} needs >= 10 samples with increasing t_s")
        lam = a[:, 1] / spec["L_1"]
        tests.append(Test(name, info[name][0], info[name][1], a[:, 0], lam, np.gradient(lam, a[:, 0]), a[:, 3],
                          a[:, 2] * lam / area))  # fmt: skip
    if not any(t.calibration for t in tests):
        raise TensileDataError(f"{csv_path}: no test is marked calibration = 1")
    return tests, {**meta, "specimen": spec}


def _elastic_columns(test: Test, spec: dict[str, float]) -> tuple[F64, F64]:
    """Columns of C_10, C_20, C_30 in sigma_m, and the electrostatic stress sigma_e (3.72)."""
    lam = test.lam
    g = 2.0 * (lam**2 - 1.0 / lam)
    inv = su_invariant(lam)
    cols = np.column_stack([g, 2.0 * g * inv, 3.0 * g * inv**2])
    field_e = np.sqrt(lam) * test.voltage / spec["L_3"]
    sigma_e = 0.5 * spec["alpha_e"] * spec["eta_b"] * spec["eps_0"] * spec["eps_r"] * field_e**2
    return cols, sigma_e


def _design(test: Test, spec: dict[str, float], cfg: Configuration, a_p: float, a_v: float) -> tuple[F64, F64]:
    """Design matrix [C_10, C_20, C_30, (k_p), (k_v, eta_v0)] and target sigma + sigma_e of one test."""
    cols, sigma_e = _elastic_columns(test, spec)
    n = len(test.t)
    xi_p, xi_v = np.empty((n, cfg.J)), np.empty((n, cfg.L))
    branch_states(test.t, test.lam, np.full(cfg.J, a_p), np.full(cfg.L, a_v), np.full(cfg.J, test.lam[0]),
                  np.full(cfg.L, test.lam[0]), xi_p, xi_v)  # fmt: skip
    parts = [cols]
    if cfg.J:
        parts.append(test.lam[:, None] - xi_p)
    if cfg.L:
        parts += [test.lam[:, None] - xi_v, test.lam_dot[:, None]]
    rows = slice(None, None, max(1, n // FIT_ROWS_PER_TEST))  # states at full rate, rows thinned for speed
    return np.hstack(parts)[rows], (test.sigma + sigma_e)[rows]


def _solve(tests: list[Test], spec: dict[str, float], cfg: Configuration, theta: F64) -> tuple[F64, F64]:
    """Variable projection: the bounded linear coefficients for log a = theta; returns (coefficients, residual)."""
    a_p = math.exp(theta[0]) if cfg.J else 0.0
    a_v = math.exp(theta[-1]) if cfg.L else 0.0
    rows, ys = [], []
    for t in tests:
        X, y = _design(t, spec, cfg, a_p, a_v)
        w = 1.0 / math.sqrt(len(y))
        rows.append(X * w)
        ys.append(y * w)
    X, y = np.vstack(rows), np.concatenate(ys)
    scale = np.maximum(np.sqrt(np.sum(X**2, axis=0)), 1e-300)
    lower = np.r_[np.full(3, -np.inf), np.zeros(X.shape[1] - 3)]
    from scipy import optimize  # imported where used: it costs 0.2 s at start-up

    sol = optimize.lsq_linear(X / scale, y, bounds=(lower * scale, np.full(X.shape[1], np.inf)), method="bvls")
    c = sol.x / scale
    return c, X @ c - y


def _parameters(cfg: Configuration, theta: F64, c: F64) -> dict[str, float]:
    p = {"C_10": float(c[0]), "C_20": float(c[1]), "C_30": float(c[2])}
    i = 3
    if cfg.J:
        a_p = math.exp(theta[0])
        p.update(k_p=float(c[i]), eta_p=float(c[i] / a_p))
        i += 1
    if cfg.L:
        a_v = math.exp(theta[-1])
        p.update(k_v=float(c[i]), eta_v=float(c[i] / a_v), eta_v0=float(c[i + 1]))
    return p


def model_of(p: dict[str, float], spec: dict[str, float]) -> MaxwellLion:
    """The fitted configuration as a :class:`MaxwellLion` (absent branches empty)."""
    lion = p.get("k_p", 0.0) > 0  # a branch fitted to k = 0 (its bound) is absent
    maxwell = p.get("k_v", 0.0) > 0
    return MaxwellLion(yeoh=(p["C_10"], p["C_20"], p["C_30"]),
                       k_p=(p["k_p"],) if lion else (), eta_p=(p["eta_p"],) if lion else (),
                       k_v=(p["k_v"],) if maxwell else (), eta_v=(p["eta_v"],) if maxwell else (),
                       eta_v0=p.get("eta_v0", 0.0), L_3=spec["L_3"], alpha_e=spec["alpha_e"], eta_b=spec["eta_b"],
                       eps_r=spec["eps_r"], eps_0=spec["eps_0"])  # fmt: skip


def _fit_data(tests: list[Test], cfg: Configuration) -> list[Test]:
    cal = [t for t in tests if t.calibration]
    if cfg.data == "calibration":
        return cal
    freqs = sorted({t.frequency_hz for t in cal})
    f = freqs[0] if cfg.data == "calibration-low" else freqs[-1]
    return [t for t in cal if t.frequency_hz == f]


def fit_configuration(tests: list[Test], spec: dict[str, float], cfg: Configuration) -> dict[str, Any]:
    """Fit one configuration on its calibration data (a grid over log a, then a local refinement)."""
    data = _fit_data(tests, cfg)
    grids = []
    if cfg.J:
        grids.append(np.linspace(math.log(0.1), math.log(1e3), 13))  # a_p = k_p / eta_p, per unit stretch
    if cfg.L:
        grids.append(np.linspace(math.log(1e-3), math.log(1e4), 15))  # a_v = 1 / tau_v [1/s]
    cost = lambda th: float(np.sum(_solve(data, spec, cfg, np.asarray(th))[1] ** 2))  # noqa: E731
    best = min((np.array(th) for th in np.array(np.meshgrid(*grids)).reshape(len(grids), -1).T), key=cost)
    lo = np.array([g[0] - 2.0 for g in grids])
    hi = np.array([g[-1] + 2.0 for g in grids])
    from scipy import optimize  # imported where used: it costs 0.2 s at start-up

    sol = optimize.least_squares(lambda th: _solve(data, spec, cfg, th)[1], best, bounds=(lo, hi), x_scale=1.0,
                                 diff_step=1e-6, xtol=1e-12, ftol=1e-12, gtol=1e-12)  # fmt: skip
    theta = sol.x if sol.cost <= 0.5 * cost(best) else best
    c, _ = _solve(data, spec, cfg, theta)
    params = _parameters(cfg, theta, c)
    model = model_of(params, spec)
    per_test = {}
    for t in tests:
        pred = model.simulate(t.t, t.lam, voltage=t.voltage)["sigma"]
        per_test[t.name] = float(np.sqrt(np.mean((pred - t.sigma) ** 2)))
    rms = lambda names: float(np.sqrt(np.mean([per_test[n] ** 2 for n in names])))  # noqa: E731
    cal_names = [t.name for t in tests if t.calibration]
    val_names = [t.name for t in tests if not t.calibration]
    return {"name": cfg.name, "J": cfg.J, "L": cfg.L, "n_params": cfg.n_params,
            "fitted_on": [t.name for t in data], "rms_kpa": rms(list(per_test)) / 1e3,
            "rms_calibration_kpa": rms(cal_names) / 1e3, "rms_validation_kpa": rms(val_names) / 1e3 if val_names else None,
            "rms_per_test_kpa": {k: v / 1e3 for k, v in per_test.items()}, "thesis_rms_kpa": THESIS_RMS_KPA.get(cfg.name),
            "parameters_si": params}  # fmt: skip


def identify(path: str | Path, loaded: tuple[list[Test], dict[str, Any]] | None = None) -> dict[str, Any]:
    """All five configurations of Table 3.7 on the tests at ``path``; the JSON of ``tplat identify hysteresis``.

    ``loaded``: what :func:`load_tests` returned for ``path``, when the caller has read it already.
    """
    tests, meta = loaded if loaded is not None else load_tests(path)
    spec = meta["specimen"]
    configs = [fit_configuration(tests, spec, cfg) for cfg in CONFIGURATIONS]
    params: dict[str, Any] = {c["name"]: c["parameters_si"] for c in configs}
    true = meta.get("true_model")
    if true:
        t = {"C_10": true["yeoh"][0], "C_20": true["yeoh"][1], "C_30": true["yeoh"][2]}
        for k in ("k_p", "eta_p", "k_v", "eta_v"):
            if true.get(k):
                t[k] = true[k][0]
        t["eta_v0"] = true.get("eta_v0", 0.0)
        params["true"] = t
    return {"data": str(path), "tests": [{"name": t.name, "frequency_hz": t.frequency_hz, "calibration": t.calibration,
                                          "samples": len(t.t)} for t in tests],
            "configurations": configs, "parameters": params, "specimen": spec}  # fmt: skip


def format_table(res: dict[str, Any]) -> str:
    """Table 3.7's layout, with the thesis' figures beside ours, and the parameters next to the true ones."""
    lines = [f"{'Model name':14s} {'J':>2s} {'L':>2s} {'params':>6s} {'RMS kPa':>8s} {'calib':>7s} {'valid':>7s} "
             f"{'thesis':>7s}"]  # fmt: skip
    for c in res["configurations"]:
        val = "-" if c["rms_validation_kpa"] is None else f"{c['rms_validation_kpa']:.2f}"
        lines.append(f"{c['name']:14s} {c['J']:2d} {c['L']:2d} {c['n_params']:6d} {c['rms_kpa']:8.2f} "
                     f"{c['rms_calibration_kpa']:7.2f} {val:>7s} {c['thesis_rms_kpa']:7.2f}")  # fmt: skip
    keys = ("C_10", "C_20", "C_30", "k_p", "eta_p", "k_v", "eta_v", "eta_v0")
    names = [c["name"] for c in res["configurations"]] + (["true"] if "true" in res["parameters"] else [])
    lines += [
        "",
        "parameters (SI: Pa, Pa s; eta_p per unit stretch: Pa)",
        f"{'':8s}" + "".join(f"{n:>14s}" for n in names),
    ]
    for k in keys:
        lines.append(f"{k:8s}" + "".join(f"{res['parameters'][n].get(k, float('nan')):14.5g}" for n in names))
    return "\n".join(lines)


def plot_fit(res: dict[str, Any], loaded: tuple[list[Test], dict[str, Any]], out: str | Path) -> None:
    """Fig. 3.21-3.23 style, each test's last cycle over stretch: the irreversible stress (3.23) sigma - sigma_m - sigma_e.

    sigma_m and sigma_e are the Maxwell-Lion fit's elastic part, subtracted from the data and
    from every model alike, so that the hysteresis loops (a few % of the stress) are visible.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tests, meta = loaded
    spec = meta["specimen"]
    freqs = sorted({t.frequency_hz for t in tests})
    volts = sorted({float(t.voltage[0]) for t in tests})
    fig, axes = plt.subplots(len(volts), len(freqs), figsize=(4.5 * len(freqs), 3.2 * len(volts)), squeeze=False)
    models = {c["name"]: model_of(c["parameters_si"], spec) for c in res["configurations"] if c["name"] in
              ("Maxwell-Lion", "Lion", "Visco")}  # fmt: skip
    for t in tests:
        ax = axes[volts.index(float(t.voltage[0]))][freqs.index(t.frequency_hz)]
        last = t.t >= t.t[-1] - 1.0 / t.frequency_hz
        ml = models["Maxwell-Lion"]
        elastic = su_stress(t.lam, t.voltage, ml.yeoh, L_3=ml.L_3, alpha_e=ml.alpha_e, eta_b=ml.eta_b, eps_r=ml.eps_r,
                            eps_0=ml.eps_0)  # fmt: skip
        ax.plot(t.lam[last], (t.sigma - elastic)[last] / 1e3, ".", ms=1.5, color="0.6", label="data")
        for name, m in models.items():
            pred = m.simulate(t.t, t.lam, voltage=t.voltage)["sigma"]
            ax.plot(t.lam[last], (pred - elastic)[last] / 1e3, lw=1.2, label=name)
        ax.set_title(f"{t.name} ({'calibration' if t.calibration else 'validation'})", fontsize=9,
                     fontweight="bold" if t.calibration else "normal")  # fmt: skip
        ax.set_xlabel("stretch lambda_1")
        ax.set_ylabel("sigma_1 - sigma_m - sigma_e [kPa]")
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    out = Path(out)
    tmp = out.with_name(f".{out.name}.partial{out.suffix}")
    fig.savefig(tmp, dpi=110)  # then renamed: a killed run leaves no half-written plot
    tmp.replace(out)
    plt.close(fig)
