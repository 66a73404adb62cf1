"""The calibration of one robot: a typed file with load, validation, save, and what it does to the estimators.

A calibration file (YAML, ``kind: tplat_calibration``, ``version: 1``) holds up to four
sections, each fitted on a calibration bag of the robot (thesis sec. 4.3.3, 5.2.3-5.2.4):

* ``length_map``: the calibrated capacitance -> length map (5.10) per DEA
  (:class:`~tplat_sensing.estimators.length_map.CalibratedLengthMap`);
* ``kinematics``: the mounting offsets a_j, b_j, v_j, w_j of (4.5)-(4.7);
* ``dynamics``: l_cr1, l_cr2, d_alpha (multiple shooting of 4.19) and tau_y (4.21), with
  ``use_in_ekf`` (the open-loop model always takes them);
* ``noise``: S_f, S_h of (5.5) tuned per estimator configuration, and ``ekf2_states`` (``ekf3_states``): the
  optional states (e.g. ``[moment]``) this robot's EKF2 (EKF3) runs with unless told otherwise (:func:`choose_states`);
  an EKF2+moment entry may carry a beam-error moment map g(alpha) (``moment_map``, ``moment_map_range``;
  :func:`fit_moment_map`), and every entry a position map dq(alpha) of its published pose
  (``position_map``; :func:`fit_position_map`);
* ``statics``: the measured alpha(Delta v) of each well (camera against the actuation voltage), which
  the controller's well map takes over the model's statics (:func:`tplat_sensing.well_statics.fit_well_statics`);
* ``prediction``: the pose accuracy the calibration predicts for the robot's other scenes
  (:func:`predicted_accuracy`; information only, no estimator reads it).

:class:`Calibration` is the one reader and writer of that file: every value is checked
(finite, in range, of the right length; unknown keys rejected) when a file is loaded, with
a :class:`CalibrationError` naming the file and field. :meth:`Calibration.apply_to` gives
the estimators' parameters, :meth:`Calibration.length_map_for` the length map and
:meth:`Calibration.config_with_noise` the tuned EKF configuration. :func:`calibrate_all`
is the whole ``tplat calibrate all`` pipeline. It runs the RLS once per bag and re-maps the
lengths for each stage, because the RLS outputs (capacitance, actuation voltage) do not
depend on the length map.

Two committed reference calibrations (:func:`reference_path`), one per rig fidelity of the
reference robot (plant seed 1): ``realistic`` (the default rig, fitted on bags/sine) and
``ideal`` (fitted on the ideal rig's sine). :func:`calibration_for_bag` picks the one that
matches the rig a bag records when no file is given.
"""

from __future__ import annotations

import math
import os
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from tplat_sensing.bag.data import BagData
from tplat_sensing.estimators.actuator import ActuatorEstimator, DeaEstimates, run_actuator_stage
from tplat_sensing.estimators.ekf import INTEGRATORS, MODELS
from tplat_sensing.estimators.length_map import (
    DEFAULT_FORM,
    PARASITIC_BOUND,
    CalibratedLengthMap,
    PhysicsLengthMap,
    fit_length_map,
)
from tplat_sensing.estimators.pose import EkfConfig, calibrate_kinematics, poses_at_camera, position_offsets
from tplat_sensing.fileio import read_yaml
from tplat_sensing.params import TPlatformParams
from tplat_sensing.tuning import NIS_WEIGHT, PoseProblem, evaluate_noise, identify_dynamics, pose_cost, tune_noise
from tplat_sensing.well_statics import V_MAX, WellStatics, fit_well_statics

KIND = "tplat_calibration"
VERSION = 1
OFFSET_NAMES = ("a_1", "b_1", "v_1", "w_1", "a_2", "b_2", "v_2", "w_2")
DYNAMICS_NAMES = ("l_cr1", "l_cr2", "d_alpha", "tau_y")
REFERENCE = "calibration_reference.yaml"  # the realistic rig's reference robot (bags/sine)
#: the committed reference calibration of each rig fidelity (tplat_sim.rig_config.FIDELITY_LEVELS)
REFERENCES = {"realistic": REFERENCE, "ideal": "calibration_ideal.yaml"}
#: The sections' order in a written file.
SECTIONS = ("length_map", "kinematics", "dynamics", "noise", "statics", "prediction")


class CalibrationError(ValueError):
    """A calibration file is malformed, out of range, or does not fit the parameters; the message says where."""

    exit_status = 2


class CalibrationFailed(CalibrationError):
    """The data do not identify the robot (a fit at its bounds, a NaN, a filter that diverges on its own bag)."""

    exit_status = 1


# --------------------------------------------------------------------------- checked readers of plain values
def _number(value: Any, where: str, *, lo: float = -math.inf, hi: float = math.inf, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise CalibrationError(f"{where}: expected a number, got {type(value).__name__} {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise CalibrationError(f"{where}: must be finite, got {v}")
    if positive and v <= 0:
        raise CalibrationError(f"{where}: must be positive, got {v:g}")
    if not lo <= v <= hi:
        raise CalibrationError(f"{where}: {v:g} is outside {lo:g} .. {hi:g}")
    return v


def _mapping(value: Any, where: str, known: Sequence[str] | None = None) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise CalibrationError(f"{where}: expected a mapping, got {type(value).__name__}")
    if known is not None:
        unknown = sorted(set(value) - set(known))
        if unknown:
            raise CalibrationError(f"{where}: unknown {', '.join(map(str, unknown))} (known: {', '.join(known)})")
    return value


def _vector(value: Any, where: str, n: int, *, positive: bool = False) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise CalibrationError(f"{where}: expected a list of {n} numbers, got {value!r}")
    return tuple(_number(v, f"{where}[{i}]", positive=positive) for i, v in enumerate(value))


def _coefficients(value: Any, where: str) -> tuple[float, ...]:
    """A polynomial's coefficients in a file: a list of 1 to 8 finite numbers."""
    if not isinstance(value, list) or not 1 <= len(value) <= 8:
        raise CalibrationError(f"{where}: expected a list of 1 to 8 numbers, got {value!r}")
    return _vector(value, where, len(value))


def _info(value: Any, where: str) -> dict[str, Any]:
    """A free-form ``fit`` record (reported figures, never used by an estimator)."""
    return dict(_mapping(value, where)) if value is not None else {}


# --------------------------------------------------------------------------- the sections
@dataclass(frozen=True)
class KinematicsCalibration:
    """Mounting offsets a_j, b_j, v_j, w_j [m] of (4.5)-(4.7), fitted on camera data (sec. 4.3.3)."""

    offsets_m: dict[str, float]
    fit: dict[str, Any] = field(default_factory=dict, compare=False)

    @classmethod
    def from_dict(cls, d: Any, where: str) -> KinematicsCalibration:
        d = _mapping(d, where, ("offsets_m", "fit"))
        offsets = _mapping(d.get("offsets_m"), f"{where}.offsets_m", OFFSET_NAMES)
        values = {k: _number(v, f"{where}.offsets_m.{k}", lo=0.0, hi=0.1, positive=True) for k, v in offsets.items()}
        return cls(values, _info(d.get("fit"), f"{where}.fit"))

    def as_dict(self) -> dict[str, Any]:
        return {"offsets_m": dict(self.offsets_m), **({"fit": self.fit} if self.fit else {})}


@dataclass(frozen=True)
class DynamicsCalibration:
    """l_cr1, l_cr2 [m], d_alpha [N m s/rad] (multiple shooting of 4.19) and tau_y [N] (4.21)."""

    values_si: dict[str, float]
    use_in_ekf: bool
    fit: dict[str, Any] = field(default_factory=dict, compare=False)

    @classmethod
    def from_dict(cls, d: Any, where: str) -> DynamicsCalibration:
        d = _mapping(d, where, ("values_si", "use_in_ekf", "fit"))
        raw = _mapping(d.get("values_si"), f"{where}.values_si", DYNAMICS_NAMES)
        limits = {"l_cr1": (0.0, 0.02), "l_cr2": (0.0, 0.02), "d_alpha": (0.0, 1.0), "tau_y": (-1e3, 1e3)}
        values = {k: _number(v, f"{where}.values_si.{k}", lo=limits[k][0], hi=limits[k][1], positive=k != "tau_y")
                  for k, v in raw.items()}  # fmt: skip
        use = d.get("use_in_ekf", True)
        if not isinstance(use, bool):
            raise CalibrationError(f"{where}.use_in_ekf: expected true or false, got {use!r}")
        return cls(values, use, _info(d.get("fit"), f"{where}.fit"))

    def as_dict(self) -> dict[str, Any]:
        return {
            "values_si": dict(self.values_si),
            "use_in_ekf": self.use_in_ekf,
            **({"fit": self.fit} if self.fit else {}),
        }


def statics_from_dict(d: Any, where: str) -> WellStatics:
    """The ``statics`` section: ``wells: {"1": {dv_v: [...], alpha_rad: [...], leave_alpha_rad, leave_dv_v}, "-1":
    ...}`` and ``fit``; the leave pair (where the platform was last seen before it left the well) is optional."""
    d = _mapping(d, where, ("wells", "fit", "method"))
    wells_doc = _mapping(d.get("wells") or {}, f"{where}.wells", ("1", "-1"))
    wells, leave = {}, {}
    for key, w in wells_doc.items():
        at = f"{where}.wells.{key}"
        w = _mapping(w, at, ("dv_v", "alpha_rad", "leave_alpha_rad", "leave_dv_v"))
        for name in ("dv_v", "alpha_rad"):
            if not isinstance(w.get(name), list) or len(w[name]) < 3:
                raise CalibrationError(f"{at}.{name}: expected a list of at least 3 numbers")
        dv = [_number(x, f"{at}.dv_v", lo=-V_MAX, hi=V_MAX) for x in w["dv_v"]]
        side = int(key)
        a_lo, a_hi = (0.0, 1.0) if side > 0 else (-1.0, 0.0)  # [rad] alpha keeps the well's sign
        alpha = [_number(x, f"{at}.alpha_rad", lo=a_lo, hi=a_hi) for x in w["alpha_rad"]]
        if any(b <= a for a, b in zip(dv, dv[1:], strict=False)):
            raise CalibrationError(f"{at}.dv_v: expected increasing values")
        if len(dv) != len(alpha):
            raise CalibrationError(f"{at}: dv_v and alpha_rad differ in length")
        wells[side] = (tuple(dv), tuple(alpha))
        if ("leave_alpha_rad" in w) != ("leave_dv_v" in w):
            raise CalibrationError(f"{at}: leave_alpha_rad and leave_dv_v go together")
        if "leave_alpha_rad" in w:
            leave[side] = (
                _number(w["leave_alpha_rad"], f"{at}.leave_alpha_rad", lo=a_lo, hi=a_hi),
                _number(w["leave_dv_v"], f"{at}.leave_dv_v", lo=-V_MAX, hi=V_MAX),
            )
    info = {**_info(d.get("fit"), f"{where}.fit"), **({"method": d["method"]} if "method" in d else {})}
    return WellStatics(wells, info, leave)


def statics_as_dict(st: WellStatics) -> dict[str, Any]:
    info = dict(st.info)
    method = info.pop("method", None)
    return {**({"method": method} if method else {}),
            "wells": {str(k): {"dv_v": list(dv), "alpha_rad": list(a),
                               **({"leave_alpha_rad": st.leave[k][0], "leave_dv_v": st.leave[k][1]}
                                  if k in st.leave else {})}
                      for k, (dv, a) in sorted(st.wells.items())},
            **({"fit": info} if info else {})}  # fmt: skip


@dataclass(frozen=True)
class NoiseEntry:
    """Tuned S_f (diagonal, per state) and S_h (per DEA, [m^2]) of (5.5) for one EKF configuration."""

    estimator: str
    integrator: str
    rate_hz: float
    s_f: tuple[float, ...]
    s_h: tuple[float, float]
    info: dict[str, Any] = field(default_factory=dict, compare=False)  # rms_before/after, cost, evaluations, ...
    augment: tuple[str, ...] = ()  # optional states (EkfConfig.augment): s_f = [EKF2's four or EKF3's six, s_d, s_b]
    moment_map: tuple[float, ...] = ()  # with "moment": g(alpha)'s coefficients [N m] (EkfConfig.moment_map)
    moment_map_range: tuple[float, float] | None = None  # [rad] the alpha range g was fitted on
    # the position map dq(alpha) of the published pose (EkfConfig.position_map, :func:`fit_position_map`):
    # {"q_x_m": [c_0..], "q_y_m": [c_0..], "alpha_rad": [c_0..] (optional), "alpha_range_rad": [lo, hi]}; empty: none
    position_map: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_dict(cls, d: Any, where: str) -> NoiseEntry:
        d = _mapping(d, where)
        est, integ = d.get("estimator"), d.get("integrator")
        if not isinstance(est, str) or est not in MODELS:
            raise CalibrationError(f"{where}.estimator: must be one of {', '.join(MODELS)}, got {est!r}")
        if not isinstance(integ, str) or integ not in INTEGRATORS:
            raise CalibrationError(f"{where}.integrator: must be one of {', '.join(INTEGRATORS)}, got {integ!r}")
        rate = _number(d.get("rate_hz"), f"{where}.rate_hz", lo=1.0, hi=1e6)
        augment = d.get("augment", [])
        if not (isinstance(augment, list) and all(isinstance(a, str) for a in augment)):
            raise CalibrationError(f"{where}.augment: a list of optional EKF states, got {augment!r}")
        try:
            augment = EkfConfig(estimator=est, augment=tuple(augment)).augment
        except ValueError as exc:
            raise CalibrationError(f"{where}.{exc}") from None
        n_model = 4 if est == "ekf2" else 6
        s_f = _vector(d.get("s_f"), f"{where}.s_f", n_model + 4 if augment else n_model, positive=not augment)
        if augment and not (min(s_f[:n_model]) > 0 and min(s_f) >= 0):
            raise CalibrationError(f"{where}.s_f: {est.upper()}'s {n_model} terms positive, the optional ones >= 0")
        s_h = _vector(d.get("s_h"), f"{where}.s_h", 2, positive=True)
        mmap, mrange = (), None
        if d.get("moment_map") is not None:
            mmap = _coefficients(d["moment_map"], f"{where}.moment_map")
            lo_hi = _vector(d.get("moment_map_range"), f"{where}.moment_map_range", 2)
            mrange = (lo_hi[0], lo_hi[1])
            try:
                EkfConfig(estimator=est, augment=augment, moment_map=mmap, moment_map_range=mrange)
            except ValueError as exc:
                raise CalibrationError(f"{where}.{exc}") from None
        pmap: dict[str, Any] = {}
        if d.get("position_map") is not None:
            w = f"{where}.position_map"
            raw = _mapping(d["position_map"], w, ("q_x_m", "q_y_m", "alpha_rad", "alpha_range_rad"))
            for key in ("q_x_m", "q_y_m", "alpha_rad"):
                if key != "alpha_rad" or raw.get(key) is not None:  # alpha's is optional (files before stop 34)
                    pmap[key] = list(_coefficients(raw.get(key), f"{w}.{key}"))
            pmap["alpha_range_rad"] = list(_vector(raw.get("alpha_range_rad"), f"{w}.alpha_range_rad", 2))
            try:
                EkfConfig(**position_map_fields(pmap))
            except ValueError as exc:
                raise CalibrationError(f"{where}.{exc}") from None
        known = ("estimator", "integrator", "rate_hz", "s_f", "s_h", "augment", "moment_map", "moment_map_range",
                 "position_map")  # fmt: skip
        info = {k: v for k, v in d.items() if k not in known}
        return cls(est, integ, rate, s_f, (s_h[0], s_h[1]), info, augment, mmap, mrange, pmap)

    @classmethod
    def from_tuning(cls, result: dict[str, Any]) -> NoiseEntry:
        """From :func:`tplat_sensing.tuning.tune_noise`'s result."""
        return cls.from_dict(result, "tuning result")

    def as_dict(self) -> dict[str, Any]:
        return {"estimator": self.estimator, "integrator": self.integrator, "rate_hz": self.rate_hz,
                **({"augment": list(self.augment)} if self.augment else {}),
                "s_f": list(self.s_f), "s_h": list(self.s_h),
                **({"moment_map": list(self.moment_map), "moment_map_range": list(self.moment_map_range or ())}
                   if self.moment_map else {}),
                **({"position_map": {k: list(v) for k, v in self.position_map.items()}} if self.position_map else {}),
                **self.info}  # fmt: skip

    @property
    def label(self) -> str:
        return f"{'+'.join((self.estimator, *self.augment))}/{self.integrator}/{self.rate_hz:g} Hz"


# --------------------------------------------------------------------------- the file
@dataclass(frozen=True)
class Calibration:
    """One robot's calibration: every section optional; see the module docstring."""

    params: str = "genb"  # the nominal parameter set the values were fitted against
    length_map: CalibratedLengthMap | None = None
    kinematics: KinematicsCalibration | None = None
    dynamics: DynamicsCalibration | None = None
    noise: tuple[NoiseEntry, ...] = ()
    noise_info: dict[str, Any] = field(default_factory=dict, compare=False)  # method, bag
    statics: WellStatics | None = None  # measured alpha(Delta v) per well, for the controller
    source: str = "<calibration>"
    header: str = ""  # comment lines written above the YAML
    invalid: tuple[str, ...] = ()  # why calibrate all refused it (written only with --write-invalid)
    prediction: dict[str, Any] = field(default_factory=dict, compare=False)  # predicted_accuracy(); information

    # ----------------------------------------------------------------- reading
    @classmethod
    def load(cls, path: str | Path | None = None) -> Calibration:
        """A calibration file; ``None`` is the committed reference-robot calibration (realistic rig)."""
        if path is None:
            text, source = resources.files("tplat_sensing.data").joinpath(REFERENCE).read_text(), REFERENCE
        else:
            p = Path(path)
            if not p.is_file():
                raise CalibrationError(f"{path}: no such calibration file")
            try:
                text = p.read_text()
            except (OSError, UnicodeDecodeError) as exc:
                raise CalibrationError(f"{path}: cannot be read as text ({exc})") from None
            source = str(p)
        try:
            doc = read_yaml(text)
        except yaml.YAMLError as exc:
            raise CalibrationError(f"{source}: not valid YAML: {' '.join(str(exc).split())}") from None
        header = "".join(line + "\n" for line in text.splitlines() if line.startswith("#"))
        return cls.from_dict(doc, source, header=header)

    @classmethod
    def from_dict(cls, doc: Any, source: str = "<calibration>", header: str = "") -> Calibration:
        if not isinstance(doc, dict) or doc.get("kind") != KIND:
            raise CalibrationError(f"{source}: not a tplat calibration file (kind: {KIND})")
        _mapping(doc, source, ("kind", "version", "params", "invalid", *SECTIONS))
        version = doc.get("version")
        if version != VERSION:
            raise CalibrationError(f"{source}: version {version!r} is not supported (this tplat reads {VERSION})")
        params = doc.get("params", "genb")
        if not isinstance(params, str) or not params:
            raise CalibrationError(f"{source}: params: expected the name of a parameter set, got {params!r}")
        where = lambda s: f"{source}: {s}"  # noqa: E731
        lmap = None
        if doc.get("length_map") is not None:
            try:
                lmap = CalibratedLengthMap.from_dict(_mapping(doc["length_map"], where("length_map")))
            except (ValueError, TypeError) as exc:
                raise CalibrationError(f"{where('length_map')}: {exc}") from None
        kin = doc.get("kinematics")
        dyn = doc.get("dynamics")
        noise_doc = _mapping(doc["noise"], where("noise")) if doc.get("noise") is not None else {}
        configs = noise_doc.get("configs") or []
        if not isinstance(configs, list):
            raise CalibrationError(f"{where('noise.configs')}: expected a list of entries")
        invalid = doc.get("invalid") or ()
        if not isinstance(invalid, (list, tuple)):
            raise CalibrationError(f"{source}: invalid: expected a list of reasons")
        prediction = _mapping(doc["prediction"], where("prediction")) if doc.get("prediction") is not None else {}
        for est in MODELS:
            states = noise_doc.get(f"{est}_states", [])
            if not (isinstance(states, list) and all(isinstance(a, str) for a in states)):
                raise CalibrationError(f"{where(f'noise.{est}_states')}: a list of optional {est.upper()} states, "
                                       f"got {states!r}")  # fmt: skip
            try:
                EkfConfig(estimator=est, augment=tuple(states))
            except ValueError as exc:
                raise CalibrationError(f"{where(f'noise.{est}_states')}: {exc}") from None
        return cls(
            invalid=tuple(str(r) for r in invalid),
            prediction=dict(prediction),
            params=params,
            length_map=lmap,
            kinematics=None if kin is None else KinematicsCalibration.from_dict(kin, where("kinematics")),
            dynamics=None if dyn is None else DynamicsCalibration.from_dict(dyn, where("dynamics")),
            noise=tuple(NoiseEntry.from_dict(e, where(f"noise.configs[{i}]")) for i, e in enumerate(configs)),
            noise_info={k: v for k, v in noise_doc.items() if k != "configs"},
            statics=None if doc.get("statics") is None else statics_from_dict(doc["statics"], where("statics")),
            source=source,
            header=header,
        )

    # ----------------------------------------------------------------- writing
    def as_dict(self) -> dict[str, Any]:
        doc: dict[str, Any] = {"kind": KIND, "version": VERSION, "params": self.params}
        if self.invalid:
            doc["invalid"] = list(self.invalid)
        if self.length_map is not None:
            doc["length_map"] = self.length_map.as_dict()
        if self.kinematics is not None:
            doc["kinematics"] = self.kinematics.as_dict()
        if self.dynamics is not None:
            doc["dynamics"] = self.dynamics.as_dict()
        if self.noise:
            doc["noise"] = {**self.noise_info, "configs": [e.as_dict() for e in self.noise]}
        if self.statics is not None:
            doc["statics"] = statics_as_dict(self.statics)
        if self.prediction:
            doc["prediction"] = self.prediction
        return _plain(doc)

    def save(self, path: str | Path) -> Path:
        """Write the file atomically (a temporary file renamed over it): a killed writer leaves the old file."""
        path = Path(path)
        if path.is_dir():
            raise CalibrationError(f"{path}: is a directory")
        text = self.header + yaml.safe_dump(self.as_dict(), sort_keys=False)
        if not self.invalid:  # never write what could not be read back (an invalid one is for inspection)
            Calibration.from_dict(read_yaml(text), str(path))
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "w") as fh:
                fh.write(text)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return path

    def with_sections(self, **sections: Any) -> Calibration:
        """A copy with sections replaced (``length_map=``, ``kinematics=``, ``dynamics=``, ``noise=``, ...)."""
        return replace(self, **sections)

    # ----------------------------------------------------------------- what it does to the estimators
    def check_usable(self) -> None:
        if self.invalid:
            raise CalibrationFailed(f"{self.source}: marked invalid by calibrate all ({'; '.join(self.invalid)}); "
                                    "it is for inspection only")  # fmt: skip

    def check_params(self, params: TPlatformParams) -> None:
        self.check_usable()
        if params.name != self.params:
            raise CalibrationError(f"{self.source}: fitted against the parameter set {self.params!r}, "
                                   f"not {params.name!r}")  # fmt: skip

    def apply_to(self, params: TPlatformParams, *, use_dynamics: bool | None = None) -> TPlatformParams:
        """Nominal parameters with the identified mounting offsets and, where they apply, dynamics.

        ``use_dynamics=None`` follows the dynamics section's ``use_in_ekf`` (what the EKF uses);
        the open-loop model passes True.
        """
        self.check_params(params)
        if self.kinematics is not None:
            params = params.replace(**self.kinematics.offsets_m)
        if self.dynamics is not None and (self.dynamics.use_in_ekf if use_dynamics is None else use_dynamics):
            params = params.replace(**self.dynamics.values_si)
        return params

    def length_map_for(
        self, params: TPlatformParams, *, physics: bool = False
    ) -> PhysicsLengthMap | CalibratedLengthMap:
        """The calibrated map (5.10); with ``physics``, the SU map (3.57). No map in the file is an error."""
        if physics:
            return PhysicsLengthMap.from_params(params)
        self.check_params(params)
        if self.length_map is None:
            raise CalibrationError(f"{self.source}: has no length_map section (calibrate lengths first, "
                                   "or use the physics map)")  # fmt: skip
        return self.length_map

    def noise_for(self, estimator: str, integrator: str, rate_hz: float,
                  augment: tuple[str, ...] = ()) -> NoiseEntry | None:  # fmt: skip
        """The tuned entry that fits a configuration best: exact, then same integrator, then same estimator.

        Among several, the nearest rate on a log scale. An augmented EKF2 takes an augmented entry if there
        is one, else a plain EKF2 entry (its four S_f terms and S_h; the augmented terms keep their values).
        """
        same = [e for e in self.noise if e.estimator == estimator and e.augment == tuple(augment)]
        if augment and not same:
            same = [e for e in self.noise if e.estimator == estimator and not e.augment]
        for pick in ([e for e in same if e.integrator == integrator and e.rate_hz == float(rate_hz)],
                     [e for e in same if e.integrator == integrator], same):  # fmt: skip
            if pick:
                return min(pick, key=lambda e: abs(math.log(e.rate_hz / rate_hz)))
        return None

    @property
    def ekf2_states(self) -> tuple[str, ...]:
        """The optional EKF2 states this robot's EKF2 runs with by default (``noise.ekf2_states``; () if none)."""
        return self.default_states("ekf2")

    def default_states(self, estimator: str) -> tuple[str, ...]:
        """The optional states this robot's ``estimator`` runs with by default (``noise.<estimator>_states``, which
        :func:`choose_states` wrote; () if none: files without EKF3's choice run plain EKF3)."""
        return EkfConfig(estimator=estimator, augment=tuple(self.noise_info.get(f"{estimator}_states", ()))).augment

    def states_for(self, estimator: str, augment: tuple[str, ...] | str | None) -> tuple[str, ...] | str:
        """``augment`` as given; None: :meth:`default_states` (what the CLI and nodes pass when the user names no
        states; ``--augment none`` is an explicit plain filter, as EkfConfig reads it)."""
        if augment is None:
            return self.default_states(estimator)
        return augment

    def config_with_noise(self, cfg: EkfConfig) -> EkfConfig:
        """``cfg`` with the best-fitting tuned S_f/S_h (unchanged if the file has none for its estimator)."""
        return with_noise(cfg, self.noise_for(cfg.estimator, cfg.integrator, cfg.rate_hz, cfg.augment))


def reference_path(fidelity: str = "realistic") -> Path:
    """The committed reference calibration of the reference robot on a rig of ``fidelity``."""
    if fidelity not in REFERENCES:
        raise CalibrationError(f"no reference calibration for a rig of fidelity {fidelity!r} "
                               f"(one of {', '.join(REFERENCES)})")  # fmt: skip
    return Path(str(resources.files("tplat_sensing.data").joinpath(REFERENCES[fidelity])))


def bag_fidelity(custom: dict[str, Any]) -> str | None:
    """The rig fidelity a bag's custom data records (``plant.fidelity.level``); None for a bag without one."""
    plant = custom.get("plant") if isinstance(custom, dict) else None
    fid = plant.get("fidelity") if isinstance(plant, dict) else None
    level = fid.get("level") if isinstance(fid, dict) else None
    return level if level in REFERENCES else None


def calibration_for_bag(calib: str | Path | None, custom: dict[str, Any]) -> Calibration:
    """``calib`` if given; else the reference calibration of the rig the bag records (realistic if none)."""
    if calib is not None:
        return Calibration.load(calib)
    level = bag_fidelity(custom)
    return Calibration.load(None if level in (None, "realistic") else reference_path(level))


def position_map_fields(pmap: dict[str, Any]) -> dict[str, Any]:
    """A file's position map ({"q_x_m", "q_y_m", ["alpha_rad",] "alpha_range_rad"}) as :class:`EkfConfig`'s fields."""
    return {"position_map": tuple(tuple(pmap[k]) for k in ("q_x_m", "q_y_m", "alpha_rad") if k in pmap),
            "position_map_range": tuple(pmap["alpha_range_rad"])}  # fmt: skip


def with_noise(cfg: EkfConfig, entry: NoiseEntry | None) -> EkfConfig:
    """``cfg`` with S_f/S_h of ``entry`` (unchanged if None), and its position map where the entry has one."""
    if entry is None:
        return cfg
    if entry.position_map and entry.augment == cfg.augment:  # fitted on this very filter's pose
        cfg = replace(cfg, **position_map_fields(entry.position_map))
    key = "s_f2" if cfg.estimator == "ekf2" else "s_f3"
    n_model = cfg.n - 4 if cfg.augment else cfg.n  # the model's own states (EKF2's four, EKF3's six)
    if cfg.augment and entry.estimator == cfg.estimator and not entry.augment and len(entry.s_f) == n_model:
        return replace(cfg, **{key: tuple(entry.s_f), "s_h": tuple(entry.s_h)})  # the augmented terms as configured
    if entry.estimator != cfg.estimator or len(entry.s_f) != cfg.n:
        raise CalibrationError(f"noise entry {entry.label}: S_f needs {cfg.n} values for {cfg.label}")
    if cfg.augment:  # the entry's terms of the states cfg has (an inactive state's noise is zero anyway)
        sf = tuple(entry.s_f)
        s_d = tuple(sf[n_model + i] if sf[n_model + i] > 0 else cfg.s_d[i] for i in range(2))
        s_b = tuple(sf[n_model + 2 + i] if sf[n_model + 2 + i] > 0 else cfg.s_b[i] for i in range(2))
        cfg = replace(cfg, **{key: sf[:n_model]}, s_d=s_d, s_b=s_b, s_h=tuple(entry.s_h))
        if entry.moment_map and "moment" in cfg.augment:  # the beam-error map tuned with these terms
            cfg = replace(cfg, moment_map=entry.moment_map, moment_map_range=entry.moment_map_range)
        return cfg
    return replace(cfg, **{key: tuple(entry.s_f), "s_h": tuple(entry.s_h)})


def _plain(o: Any) -> Any:
    """numpy scalars and arrays as plain Python (YAML-safe)."""
    if isinstance(o, dict):
        return {k: _plain(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_plain(v) for v in o]
    return o.tolist() if hasattr(o, "tolist") else o


# --------------------------------------------------------------------------- fitting on a calibration bag
def length_targets(data: BagData, dea: DeaEstimates, params: TPlatformParams, *,
                   skip_s: float = 0.2) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:  # fmt: skip
    """The RLS capacitance and actuation voltage at the camera frames, and the target DEA lengths there.

    Target: the camera's pivot distance - 2 l_crj (the l_DE of 4.7). Returns (C, v, l, frames).
    """
    inside, cap, volt = _at_camera_frames(data, dea, skip_s)
    target = data.camera_pivot[inside] - 2 * np.array([params.l_cr1, params.l_cr2])
    return cap, volt, target, int(inside.sum())


def _at_camera_frames(data: BagData, dea: DeaEstimates, skip_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The camera frames inside the valid RLS estimates (mask), and C, v interpolated to them."""
    if not len(data.camera_stamp):
        raise CalibrationError("the bag has no camera/dea_lengths messages to calibrate against")
    good = (dea.health == 0).all(axis=1) & np.isfinite(dea.capacitance).all(axis=1)
    good &= (dea.stamp_ns - data.block_stamp[0]) / 1e9 > skip_s
    if good.sum() < 2:
        raise CalibrationError("the bag has too few valid capacitance estimates to calibrate on")
    ts = dea.stamp_ns[good]
    inside = (data.camera_stamp >= ts[0]) & (data.camera_stamp <= ts[-1])
    tc = data.camera_stamp[inside]
    cap = np.column_stack([np.interp(tc, ts, dea.capacitance[good, j]) for j in range(2)])
    volt = np.column_stack([np.interp(tc, ts, dea.actuation_voltage[good, j]) for j in range(2)])
    return inside, cap, volt


def fit_lengths(data: BagData, dea: DeaEstimates, params: TPlatformParams, bag: str, *,
                form: str = DEFAULT_FORM) -> CalibratedLengthMap:  # fmt: skip
    """The length map (5.10) per DEA in ``form`` against the camera (:func:`length_targets`,
    :func:`tplat_sensing.estimators.length_map.fit_length_map`)."""
    cap, volt, target, frames = length_targets(data, dea, params)
    lmap = fit_length_map(cap, volt, target, (params.dea_c0(0), params.dea_c0(1)), form=form)
    lmap.info.update({"bag": bag, "camera_frames": frames,
                      "target": f"camera pivot distance - 2 l_cr (l_cr = {params.l_cr1 * 1e3:.4f} / "
                                f"{params.l_cr2 * 1e3:.4f} mm)"})  # fmt: skip
    return lmap


def fit_kinematics(data: BagData, params: TPlatformParams, bag: str) -> KinematicsCalibration:
    """Mounting offsets from the camera's poses and pivot distances (sec. 4.3.3)."""
    if not len(data.camera_stamp):
        raise CalibrationError(f"{bag}: no camera messages to calibrate against")
    n = min(len(data.camera_q), len(data.camera_pivot))
    _p, info = calibrate_kinematics(params, data.camera_q[:n], data.camera_pivot[:n])
    return KinematicsCalibration(dict(info["offsets_m"]), {
        "frames": info["frames"], "rms_residual_mm": info["rms_residual_mm"], "bag": bag,
        "identifiability": info["identifiability"],
        "identifiability_with_prior": info.get("identifiability_with_prior", []),
        "prior_sigma_m": info.get("prior_sigma_m"),
        "method": "maximum a posteriori: least squares of camera pivot distances (4.5)-(4.7) at camera poses, "
                  "a Gaussian prior at the offsets' assembly tolerance (pose.OFFSET_PRIOR_SIGMA)"})  # fmt: skip


def fit_statics(data: BagData, dea: DeaEstimates, bag: str) -> WellStatics:
    """The measured alpha(Delta v) of each well (:func:`tplat_sensing.well_statics.fit_well_statics`): the camera's
    alpha against the RLS actuation voltages' difference (4.29) at the camera frames."""
    inside, _cap, volt = _at_camera_frames(data, dea, 0.2)
    n = min(len(data.camera_q), len(inside))
    inside = inside[:n]
    m = int(inside.sum())
    t = (data.camera_stamp[:n][inside] - data.block_stamp[0]) / 1e9
    st = fit_well_statics(t, volt[:m, 0] - volt[:m, 1], data.camera_q[:n][inside][:, 2])
    return WellStatics(st.wells, {"method": STATICS_METHOD, "bag": bag, **st.info}, st.leave)


STATICS_METHOD = ("medians of the camera's alpha in 100 V bins of the actuation Delta v per well, the first 1 s "
                  "of each stay in a well and the last 1 s before it left left out, the polynomial of the highest "
                  "degree <= 3 that falls monotonically fitted through them; the leave pair: the most cautious alpha "
                  "and the furthest Delta v 1 s before the platform left the well "
                  "(tplat_sensing.well_statics.fit_well_statics)")  # fmt: skip


def actuator_outputs(data: BagData, params: TPlatformParams) -> DeaEstimates:
    """The RLS over the whole bag, once; the lengths of any map follow by :meth:`DeaEstimates.remapped`."""
    return run_actuator_stage(data, ActuatorEstimator(PhysicsLengthMap.from_params(params)))[0]


def pose_problem(data: BagData, dea: DeaEstimates, calib: Calibration, nominal: TPlatformParams, *,
                 use_dynamics: bool | None = None) -> PoseProblem:  # fmt: skip
    """What the pose-level fits work on: the bag's lengths under ``calib``'s map, its parameters, the camera."""
    if not len(data.camera_stamp):
        raise CalibrationError("the bag has no camera/pose messages to calibrate against")
    d = dea.remapped(calib.length_map_for(nominal))
    return PoseProblem(calib.apply_to(nominal, use_dynamics=use_dynamics), d.stamp_ns, d.length,
                       d.actuation_voltage, (d.health == 0).all(axis=1), data.camera_stamp, data.camera_q,
                       data.duration)  # fmt: skip


#: the degree of the beam-error moment map g(alpha) (:func:`fit_moment_map`)
MOMENT_MAP_DEGREE = 2
MOMENT_MAP_METHOD = (f"least squares of a degree-{MOMENT_MAP_DEGREE} polynomial in alpha to the tuned EKF2+moment "
                     "filter's moment state over its alpha on the calibration bag; the noise tuned again with it; "
                     "kept only where the tuned camera cost is lower than without it")  # fmt: skip


def fit_moment_map(problem: PoseProblem, cfg: EkfConfig, degree: int = MOMENT_MAP_DEGREE
                   ) -> tuple[tuple[float, ...], tuple[float, float]]:  # fmt: skip
    """The beam-error moment map g(alpha) of EKF2+moment (:data:`tplat_sensing.estimators.ekf.N_PARAMS`).

    The random-walk moment d_alpha of a tuned EKF2+moment filter takes up, on the calibration bag,
    the moment the reduced model (4.21)-(4.26) gets wrong. Where that error depends on the pose (a
    backbone that is not the BCM (4.12): the strip's moment differs from the BCM's by an amount that
    changes with alpha, differently in each well), the random walk lags every fast change of alpha
    (a push, a switch). g is the part of d_alpha that is a function of alpha: a polynomial fitted
    by least squares to (alpha, d_alpha + g_cfg(alpha)) over the filter's track, on the alpha range
    that track covers (g is held constant beyond it). Returns (coefficients c_0.., (alpha_lo, alpha_hi)).
    """
    if "moment" not in cfg.augment:
        raise ValueError(f"a moment map needs the moment state, not {cfg.label}")
    _err, track = evaluate_noise(problem, cfg, max_resets=None)
    alpha, moment = track.x[:, 1], track.x[:, 5]
    ok = np.isfinite(alpha) & np.isfinite(moment)
    if ok.sum() < 10 * (degree + 1):
        raise CalibrationError(f"moment map: {int(ok.sum())} finite states, too few to fit")
    a, moment = alpha[ok], moment[ok]
    if cfg.moment_map:  # what the filter's own map already carried
        moment = moment + np.polynomial.polynomial.polyval(np.clip(a, *cfg.moment_map_range), cfg.moment_map)
    coef = np.polynomial.polynomial.polyfit(a, moment, degree)
    return tuple(float(c) for c in coef), (float(max(a.min(), -1.5)), float(min(a.max(), 1.5)))


#: the degree of the position map's polynomials dq_x(alpha), dq_y(alpha), dalpha(alpha) (:func:`fit_position_map`)
POSITION_MAP_DEGREE = 3
POSITION_MAP_METHOD = (f"least squares of degree-{POSITION_MAP_DEGREE} polynomials in the filter's alpha to the "
                       "camera's q_x, q_y and alpha minus the tuned filter's, at the calibration bag's camera frames "
                       "(after the first 0.5 s); tangent lines beyond the alpha range fitted on; the filter "
                       "itself unchanged")  # fmt: skip


def fit_position_map(problem: PoseProblem, cfg: EkfConfig, degree: int = POSITION_MAP_DEGREE
                     ) -> tuple[dict[str, Any], dict[str, Any]]:  # fmt: skip
    """The position map dq(alpha) of a tuned filter's published pose (:attr:`EkfConfig.position_map`).

    The reduced model's kinematics (4.5)-(4.7), (4.21) with the BCM (4.12) are an effective model:
    where the robot's strip is not the BCM (the realistic rig's elastica; the thesis' hardware),
    EKF2's q_y(r) is off by an amount that grows with |alpha| (design notes sec. 14: -0.46 mm past
    17 deg on bags/manual_pushing), and the filter's q_x, fitted to lengths that this q_y also
    shifts, takes a bias of its own. Both are functions of the pose. The map is that part: the
    camera's q_x, q_y minus the filter's at each camera frame of the calibration bag, fitted by
    least squares with polynomials in the filter's alpha. The same holds for alpha: on the realistic rig
    its error is a bias of a few tenths of a degree that differs between the wells (robot 12 of the robot
    study: +0.33 deg in its positive well, -0.16 deg in its negative one on `steps`; design notes sec. 14,
    stop 34), so alpha gets its polynomial too. It corrects the published pose only; the filter's state,
    innovations and covariance are its own. Returns ({"q_x_m", "q_y_m", "alpha_rad", "alpha_range_rad"},
    the fit's record: RMS of q_x, q_y [mm] and alpha [deg] without and with the map, frames).
    """
    base = replace(cfg, position_map=())
    _err, track = evaluate_noise(problem, base, max_resets=None)
    sel, est = poses_at_camera(track, problem.cam_t, 0.5)
    resid = problem.cam_q[sel, :3] - est[:, :3]
    ok = np.isfinite(resid).all(axis=1)
    if ok.sum() < 20 * (degree + 1):
        raise CalibrationError(f"position map: {int(ok.sum())} camera frames with a finite estimate, too few to fit")
    a, resid = est[ok, 2], resid[ok]
    lo_hi = [float(max(a.min(), -1.5)), float(min(a.max(), 1.5))]
    if not lo_hi[1] - lo_hi[0] > math.radians(1.0):
        raise CalibrationError(f"position map: the filter's alpha spans only {math.degrees(np.ptp(a)):.2f} deg")
    coef = [[float(c) for c in np.polynomial.polynomial.polyfit(a, resid[:, k], degree)] for k in range(3)]
    pmap = {"q_x_m": coef[0], "q_y_m": coef[1], "alpha_rad": coef[2], "alpha_range_rad": lo_hi}
    after = resid - position_offsets(replace(base, **position_map_fields(pmap)), a)
    rms = lambda r: [float(np.sqrt(np.mean(r[:, k] ** 2)) * 1e3) for k in range(2)]  # noqa: E731
    rms_alpha = lambda r: float(np.degrees(np.sqrt(np.mean(r[:, 2] ** 2))))  # noqa: E731
    return pmap, {"method": POSITION_MAP_METHOD, "degree": degree, "frames": int(ok.sum()),
                  "rms_without_mm": rms(resid), "rms_with_mm": rms(after),
                  "alpha_rms_without_with_deg": [rms_alpha(resid), rms_alpha(after)]}  # fmt: skip


def _log_tuned(e: NoiseEntry, log: Callable[[str], None], what: str = "") -> None:
    b, a = e.info["rms_before"], e.info["rms_after"]
    log(f"  tuned {e.label}{what} in {e.info['evaluations']} runs ({e.info['seconds']:.0f} s): "
        f"q_x {b['q_x_mm']:.3f} -> {a['q_x_mm']:.3f} mm, q_y {b['q_y_mm']:.3f} -> {a['q_y_mm']:.3f} mm, "
        f"alpha {b['alpha_deg']:.3f} -> {a['alpha_deg']:.3f} deg"
        + (f"; tuned again from the {e.info['start']}'s noise: cost {e.info['tuned_costs']['given']:.3f} -> "
           f"{e.info['cost_after']:.3f}" if e.info.get("start", "given") != "given" else ""))  # fmt: skip


def tune_configs(problem: PoseProblem, configs: Sequence[EkfConfig], *, max_evals: int = 150,
                 moment_map: bool = True, position_map: bool = True,
                 log: Callable[[str], None] = print) -> tuple[NoiseEntry, ...]:  # fmt: skip
    """S_f/S_h tuned per configuration (:func:`tplat_sensing.tuning.tune_noise`).

    ``moment_map``: an EKF2 with the moment state then gets its beam-error map (:func:`fit_moment_map`)
    and is tuned again with it; the entry keeps the map only if its tuned camera cost is lower.
    ``position_map``: then every tuned entry gets the position map of its published pose
    (:func:`fit_position_map`; the noise and the costs the EKF2 choice compares are those without it).
    """
    entries = []
    for base in configs:
        e = NoiseEntry.from_tuning(tune_noise(problem, base, max_evals=max_evals))
        _log_tuned(e, log)
        if moment_map and "moment" in base.augment and base.estimator == "ekf2" and math.isfinite(e.info["cost_after"]) \
                and e.info["cost_after"] < 1e12:  # fmt: skip
            tuned = with_noise(base, e)
            try:
                coef, lo_hi = fit_moment_map(problem, tuned)
            except CalibrationError as exc:
                log(f"  no moment map for {e.label}: {exc}")
            else:
                mapped = replace(tuned, moment_map=coef, moment_map_range=lo_hi)
                m = NoiseEntry.from_tuning(tune_noise(problem, mapped, max_evals=max_evals))
                _log_tuned(m, log, " with its moment map")
                fit = {"method": MOMENT_MAP_METHOD, "degree": MOMENT_MAP_DEGREE, "coefficients": list(coef),
                       "alpha_range_rad": list(lo_hi), "cost_without_with": [e.info["cost_after"],
                                                                             m.info["cost_after"]]}  # fmt: skip
                keep = m.info["cost_after"] < e.info["cost_after"] and bool(m.moment_map)
                fit["kept"] = keep
                log(f"  moment map g(alpha) = {' '.join(f'{c:+.3g}' for c in coef)} (ascending, N m over rad) on "
                    f"{math.degrees(lo_hi[0]):.1f}..{math.degrees(lo_hi[1]):.1f} deg: tuned camera cost "
                    f"{e.info['cost_after']:.3f} without, {m.info['cost_after']:.3f} with: "
                    + ("kept" if keep else "left out"))  # fmt: skip
                e = replace(m if keep else e, info={**(m if keep else e).info, "moment_map_fit": fit})
        if position_map and math.isfinite(e.info["cost_after"]) and e.info["cost_after"] < 1e12:
            try:
                pmap, fit = fit_position_map(problem, with_noise(base, e))
            except CalibrationError as exc:
                log(f"  no position map for {e.label}: {exc}")
            else:
                e = replace(e, position_map=pmap, info={**e.info, "position_map_fit": fit})
                w, wo = fit["rms_with_mm"], fit["rms_without_mm"]
                aw = fit["alpha_rms_without_with_deg"]
                log(f"  position map dq(alpha) of {e.label} on {math.degrees(pmap['alpha_range_rad'][0]):.1f}.."
                    f"{math.degrees(pmap['alpha_range_rad'][1]):.1f} deg: camera RMS q_x {wo[0]:.3f} -> {w[0]:.3f} "
                    f"mm, q_y {wo[1]:.3f} -> {w[1]:.3f} mm, alpha {aw[0]:.3f} -> {aw[1]:.3f} deg")  # fmt: skip
        entries.append(e)
    return tuple(entries)


#: what ``tplat calibrate all`` and ``tplat tune`` tune by default: plain EKF2 and EKF2+moment, and plain EKF3 and
#: EKF3+moment, between which the calibration chooses per estimator (:func:`choose_states`)
DEFAULT_CONFIGS = "ekf2:rk4:1000,ekf2+moment:rk4:1000,ekf3:sdirk:1000,ekf3+moment:sdirk:1000"
#: plain EKF2 is chosen over an augmented one only if its tuned camera cost is this fraction below it
STATES_MARGIN = 0.10
STATES_METHOD = ("the augmented entry of the lowest tuned camera cost (tuning.pose_cost) on the calibration "
                 f"bag, unless the plain filter's cost is at least {STATES_MARGIN:.0%} below it and its alpha RMS "
                 "is lower too")  # fmt: skip
#: EKF3 always takes its augmented entry: the calibration bag has no push, and what the moment state is for
#: shows only under pushes. The ideal 20-robot study of stop 35 (docs/design-notes.md sec. 14): EKF2's rule
#: kept plain EKF3 on 7 robots, 3 of which (8, 66, 76) then reset on manual_pushing; EKF3+moment, forced, had
#: the same p90 on the voltage scenes (alpha 0.154-0.189 deg against plain's 0.152-0.191) and pushing p90
#: 0.857 deg against 1.155, with 1 reset over the 20 robots against plain's 7.
STATES_METHOD_EKF3 = "the augmented entry of the lowest tuned camera cost (tuning.pose_cost) on the calibration bag"


def choose_states(noise: Sequence[NoiseEntry], estimator: str = "ekf2") -> tuple[tuple[str, ...], dict[str, float]]:
    """The optional states a robot's ``estimator`` needs, from its tuned entries (plain and augmented, same rate).

    Written for EKF2 (below). EKF3 takes its augmented entry of the lowest tuned cost whatever plain EKF3's
    cost (:data:`STATES_METHOD_EKF3`: a choice from the study across robots, not from the calibration bag).

    A disturbance the reduced model (4.21)-(4.26) lacks (a backbone that is not the BCM (4.12), a push)
    biases plain EKF2's innovations. An augmented EKF2 (a random-walk moment, force or length bias) takes
    it up. The choice is the augmented entry of the lowest tuned camera cost on the calibration bag;
    plain EKF2 only where its cost is at least :data:`STATES_MARGIN` below that one's and its alpha RMS is
    lower too. The burden is on plain EKF2 because the calibration bag understates what the states are
    for, and alpha is what the pose's consumers close their loops on:
    - the bag has no push, and a q_x bias of the kinematic offsets fills most of either filter's cost;
    - on the realistic rig the moment state trades some q_x for alpha on some robots (robot 10:
      q_x 0.38 -> 0.74 mm, alpha 0.42 -> 0.26 deg), and there the cost alone chose plain EKF2, whose
      loop then tracked steps at 0.44 deg against the moment filter's 0.15 (design notes sec. 14);
    - across robots the moment state lowered the p90 of alpha and of q_x on every scene and the resets
      from 30 to 9 (sec. 12), and it keeps P consistent where plain EKF2's NEES is 3-16x its bound.
    Where it has nothing to take up (the ideal reference) it loses in both (cost 2.1x, alpha 0.193 against
    0.170 deg), and plain EKF2 is kept.
    Returns the states and the costs compared (label -> cost).
    """
    tuned = [e for e in noise if e.estimator == estimator and math.isfinite(e.info.get("cost_after", math.nan))]
    plain = [e for e in tuned if not e.augment]
    if not plain:
        return (), {}
    base = min(plain, key=lambda e: abs(math.log(e.rate_hz / 1000.0)))
    same = [e for e in tuned if e.rate_hz == base.rate_hz and e.integrator == base.integrator]
    costs = {"+".join((estimator, *e.augment)): float(e.info["cost_after"]) for e in same}
    augmented = [e for e in same if e.augment]
    if not augmented:
        return (), costs
    best = min(augmented, key=lambda e: (e.info["cost_after"], len(e.augment)))
    a_plain, a_best = _alpha_rms(base), _alpha_rms(best)  # nan (not recorded): the cost alone decides
    if estimator == "ekf2" and base.info["cost_after"] < (1.0 - STATES_MARGIN) * best.info["cost_after"] \
            and not a_plain > a_best:  # fmt: skip
        return (), costs
    return best.augment, costs


def _alpha_rms(e: NoiseEntry) -> float:
    """The tuned entry's alpha RMS against the camera on the calibration bag (nan: not recorded)."""
    return float(e.info.get("rms_after", {}).get("alpha_deg", math.nan))


NOISE_METHOD = ("Nelder-Mead in log10(S_f, S_h) of the squared camera pose error per DoF target "
                f"+ {NIS_WEIGHT:g} log(mean NIS / 2)^2 from the defaults, and again from the reference "
                "calibrations' values where one is below that result (tplat_sensing.tuning.NOISE_STARTS)")  # fmt: skip


def noise_info(noise: Sequence[NoiseEntry], bag: str) -> dict[str, Any]:
    """The noise section's header: method, bag and the EKF2 and EKF3 states chosen (:func:`choose_states`)."""
    info: dict[str, Any] = {"method": NOISE_METHOD, "bag": bag}
    for est in MODELS:
        states, costs = choose_states(noise, est)
        if len(costs) > 1:
            method = STATES_METHOD if est == "ekf2" else STATES_METHOD_EKF3
            info.update({f"{est}_states": list(states), f"{est}_choice": costs, f"{est}_states_method": method})
    return info


def calibrate_all(data: BagData, nominal: TPlatformParams, configs: Sequence[EkfConfig], *, bag: str,
                  dynamics: bool = True, max_evals: int = 150, seconds: float | None = None,
                  length_map_form: str = DEFAULT_FORM, log: Callable[[str], None] = print) -> Calibration:  # fmt: skip
    """Every stage on one calibration bag: length map, kinematics, dynamics, length map again, noise.

    The RLS runs once; each stage re-maps its lengths. The EKF takes the identified dynamics
    only where they lower its camera error on this bag (``dynamics.use_in_ekf``).
    ``length_map_form``: :func:`tplat_sensing.estimators.length_map.fit_length_map`'s form.
    """
    t0 = time.perf_counter()
    dea = actuator_outputs(data, nominal)
    lmap = fit_lengths(data, dea, nominal, bag, form=length_map_form)
    kin = fit_kinematics(data, nominal, bag)
    r_l, r_k = lmap.info["rms_residual_mm"], kin.fit["rms_residual_mm"]
    cp = lmap.info.get("parasitic_c_over_c_ref")
    log(f"  1 length map (5.10), {lmap.info['form']} form: residual {r_l[0]:.4f} / {r_l[1]:.4f} mm"
        + (f", parasitic C {cp[0] * 100:+.2f} / {cp[1] * 100:+.2f} % of C_0" if cp else ""))  # fmt: skip
    log(f"  2 kinematics (4.5)-(4.7): residual {r_k[0]:.4f} / {r_k[1]:.4f} mm")
    calib = Calibration(params=nominal.name, length_map=lmap, kinematics=kin, source=bag)
    if dynamics:
        raw = identify_dynamics(pose_problem(data, dea, calib, nominal, use_dynamics=False))
        dyn = DynamicsCalibration(dict(raw["values_si"]), True, dict(raw["fit"]))
        v, f = dyn.values_si, dyn.fit
        log(f"  3 dynamics: l_cr {v['l_cr1'] * 1e3:.4f} / {v['l_cr2'] * 1e3:.4f} mm, "
            f"d_alpha x{v['d_alpha'] / nominal.d_alpha:.3f}, tau_y {v['tau_y']:.3f} N; segment RMS alpha "
            f"{f['segment_rms_before']['alpha_deg']:.3f} -> {f['segment_rms_after']['alpha_deg']:.3f} deg")  # fmt: skip
        calib = calib.with_sections(dynamics=dyn)
        # the DEA length is the pivot distance minus 2 l_cr: the map refitted with the identified l_cr
        with_dyn = calib.with_sections(length_map=fit_lengths(data, dea, calib.apply_to(nominal), bag,
                                                              form=length_map_form))  # fmt: skip
        costs = [pose_cost(evaluate_noise(pose_problem(data, dea, c, nominal, use_dynamics=u), EkfConfig())[0], 0.0)
                 for c, u in ((calib, False), (with_dyn, True))]  # fmt: skip
        use = costs[1] < costs[0]
        dyn = replace(dyn, use_in_ekf=use, fit={**dyn.fit, "ekf2_cost_without_with": costs})
        calib = (with_dyn if use else calib).with_sections(dynamics=dyn)
        log(f"  4 EKF2 camera cost without / with the identified dynamics: {costs[0]:.3f} / {costs[1]:.3f}: "
            + ("the EKF uses them (length map refitted with the identified l_cr)" if use
               else "the EKF keeps the nominal dynamics, the open-loop model uses them"))  # fmt: skip
    calib = calib.with_sections(statics=fit_statics(data, dea, bag))
    log("  5 statics (the controller's well map): " + statics_summary(calib.statics))
    log("  6 noise:")
    problem = pose_problem(data, dea, calib, nominal).window(seconds)
    noise = tune_configs(problem, configs, max_evals=max_evals, log=log)
    calib = calib.with_sections(noise=noise, noise_info=noise_info(noise, bag))
    for est in MODELS:
        if calib.noise_info.get(f"{est}_choice"):
            choice = ", ".join(f"{k} {v:.3f}" for k, v in calib.noise_info[f"{est}_choice"].items())
            log(f"  7 {est.upper()} states (tuned camera cost: {choice}): "
                + ("+".join((est, *calib.default_states(est))) + " by default"))  # fmt: skip
    log("  identifiability (cond of the fit's Jacobian; standard deviations):")
    for line in identifiability_summary(calib):
        log("    " + line)
    calib = calib.with_sections(prediction=predicted_accuracy(calib, data, dea, nominal))
    log("  predicted pose accuracy on the robot's other scenes (RMS; its calibration-uncertainty part):")
    for label, rms in calib.prediction["rms"].items():
        u = calib.prediction["calibration_uncertainty_rms"]
        log(f"    {label}: q_x {rms['q_x_mm']:.3f} mm ({u['q_x_mm']:.3f}), q_y {rms['q_y_mm']:.3f} mm "
            f"({u['q_y_mm']:.3f}), alpha {rms['alpha_deg']:.3f} deg ({u['alpha_deg']:.3f})")  # fmt: skip
    if "warning" in calib.prediction:
        log(f"  WARNING: {calib.prediction['warning']}")
    reasons = refusal_reasons(calib, data, dea, nominal)
    log(f"  calibrated in {time.perf_counter() - t0:.0f} s")
    return calib.with_sections(invalid=tuple(reasons))


def statics_summary(st: WellStatics | None) -> str:
    """One line per well of a statics section: its measured Delta v range and angles, or why it was left out."""
    if st is None:
        return "none"
    parts = []
    for key, w in sorted(st.info.get("wells", {}).items(), key=lambda kv: -int(kv[0])):
        side = int(key)
        if side in st.wells:
            dv, a = st.wells[side]
            left = (f"; 1 s before it left: up to {st.leave[side][1]:.0f} V, alpha {math.degrees(st.leave[side][0]):.2f}"
                    " deg at the most cautious" if side in st.leave else "")  # fmt: skip
            parts.append(f"well {side:+d}: Delta v {dv[0]:.0f}..{dv[-1]:.0f} V, alpha {math.degrees(a[0]):.2f}.."
                         f"{math.degrees(a[-1]):.2f} deg (fit RMS {w.get('rms_residual_deg', math.nan):.3f} deg){left}")  # fmt: skip
        else:
            parts.append(f"well {side:+d}: left to the model ({w.get('left_out', 'not measured')})")
    return "; ".join(parts) or "no well measured"


#: poses whose |det dz/dr| is below this fraction of the bag's median are near the singular curve (left out)
SINGULAR_FRACTION = 0.1
PREDICTION_METHOD = (
    "RMS = sqrt(tuned in-sample RMS on the calibration bag^2 + calibration-uncertainty RMS^2); the latter "
    "propagates the offsets' and the length map's posterior covariances (identifiability_with_prior) through "
    "the reduced model's length Jacobian (4.26) at the calibration bag's camera poses: "
    "Sigma_r = J_r^-1 (G Sigma_theta G^T + M Sigma_map M^T) J_r^-T, averaged over the poses (those within "
    "|det J_r| < 0.1 x its median, near the inversion's singular curve, left out)"
)


def predicted_accuracy(calib: Calibration, data: BagData, dea: DeaEstimates, nominal: TPlatformParams, *,
                       every: int = 10) -> dict[str, Any]:  # fmt: skip
    """The pose accuracy ``calib`` predicts for the robot's other scenes (``prediction`` section).

    The filter's own error is the tuned in-sample RMS on the calibration bag (noise entries). What
    a new scene adds is the calibration's bias, which the camera residuals of the fits cannot show:
    its size is the fits' posterior covariance (offsets of (4.5)-(4.7); length map coefficients of
    (5.10)), pushed through the reduced model's lengths z = l(q(r)) (4.26) at every ``every``-th
    camera pose of the bag: delta r = J_r^-1 (G delta theta + M delta p), J_r = dz/dr, G = dz/dtheta
    (finite differences), M = d map / d p at the frame's (C, v). The fits' residuals are correlated
    in time, so their covariances (independent residuals) are a lower bound; the robot study
    compares the prediction with what each robot's scenes achieve. Poses near the inversion's singular
    curve (|det J_r| below :data:`SINGULAR_FRACTION` of the bag's median) are left out.
    """
    from tplat_sensing.models.kernels import kernels
    from tplat_sensing.models.tplatform import reduced_qy_derivatives
    from tplat_sensing.params import PARAM_NAMES

    params = calib.apply_to(nominal)
    p = params.to_vector()
    inside, cap, volt = _at_camera_frames(data, dea, 0.2)
    q = data.camera_q[inside][::every]
    cap, volt = cap[::every], volt[::every]
    ok = np.isfinite(q).all(axis=1) & np.isfinite(cap).all(axis=1) & np.isfinite(volt).all(axis=1)
    q, cap, volt = q[ok], cap[ok], volt[ok]
    kin = calib.kinematics.fit.get("identifiability_with_prior") if calib.kinematics else None
    if not kin:
        kin = calib.kinematics.fit.get("identifiability") if calib.kinematics else None
    lm_info = calib.length_map.info if calib.length_map is not None else {}
    lm = lm_info.get("identifiability_with_prior") or lm_info.get("identifiability")
    lm_c_p = (lm_info.get("parasitic_c_over_c_ref", [0.0, 0.0]) if "identifiability_with_prior" in lm_info
              else [0.0, 0.0])  # the map's covariance is on (d, a) with (c - c_p) or on the free p  # fmt: skip
    z = np.empty(2)
    Js = np.empty((len(q), 2, 2))
    for k, qk in enumerate(q):
        kernels.reduced_length_jacobian(np.array([qk[0], qk[2]]), p, Js[k])
    dets = np.where(np.isfinite(Js).all(axis=(1, 2)), np.abs(np.linalg.det(Js)), 0.0)
    # near the kinematic inversion's singular curve (crossed during a switch, Fig. 5.6c) the lengths do not
    # hold the pose, the model does: J_r^-1 would blow up there, the EKF does not. Those poses are left out.
    regular = dets > SINGULAR_FRACTION * (np.median(dets) if len(dets) else 0.0)
    var = np.zeros(3)
    h = 1e-7  # [m] finite-difference step of the offsets
    for qk, Jr, ck, vk in zip(q[regular], Js[regular], cap[regular], volt[regular], strict=True):
        r = np.array([qk[0], qk[2]])
        Sz = np.zeros((2, 2))
        for j in range(2):
            if kin and "covariance" in kin[j]:  # (files written before the covariance was stored have none)
                names = kin[j]["parameters"]
                G = np.empty(len(names))
                for i, name in enumerate(names):
                    dp = np.zeros_like(p)
                    dp[PARAM_NAMES.index(name)] = h
                    kernels.reduced_lengths(r, p + dp, z)
                    zp = z[j]
                    kernels.reduced_lengths(r, p - dp, z)
                    G[i] = (zp - z[j]) / (2 * h)
                Sz[j, j] += G @ np.asarray(kin[j]["covariance"]) @ G
            if lm and "covariance" in lm[j]:
                cj, vj = ck[j] / calib.length_map.c_ref[j], vk[j] / calib.length_map.v_ref
                vp = vj ** np.arange(4)
                M = np.r_[vp, (cj - lm_c_p[j]) * vp]
                Sz[j, j] += M @ np.asarray(lm[j]["covariance"]) @ M
        Ji = np.linalg.inv(Jr)
        Sr = Ji @ Sz @ Ji.T
        dqy = reduced_qy_derivatives(r, params)[1]  # d q_y / d r of (4.21)
        var += [Sr[0, 0], dqy @ Sr @ dqy, Sr[1, 1]]
    used = int(regular.sum())
    unc = np.sqrt(var / max(used, 1))
    unc_d = {"q_x_mm": float(unc[0] * 1e3), "q_y_mm": float(unc[1] * 1e3), "alpha_deg": float(np.degrees(unc[2]))}
    rms = {}
    for e in calib.noise:
        after = dict(e.info.get("rms_after") or {})
        if "position_map_fit" in e.info:  # the published pose carries the map
            after["q_x_mm"], after["q_y_mm"] = e.info["position_map_fit"]["rms_with_mm"]
            if "alpha_rms_without_with_deg" in e.info["position_map_fit"]:  # maps with alpha (stop 34 on)
                after["alpha_deg"] = e.info["position_map_fit"]["alpha_rms_without_with_deg"][1]
        rms[e.label] = {k: float(math.hypot(float(after.get(k, math.nan)), unc_d[k])) for k in unc_d}
    alpha = data.camera_q[inside, 2]
    share = {"positive": float(np.mean(alpha > 0)), "negative": float(np.mean(alpha < 0))} if len(alpha) else {}
    out = {"method": PREDICTION_METHOD, "poses": used, "poses_near_singular_left_out": int(len(q) - used),
           "calibration_uncertainty_rms": unc_d, "rms": rms, "well_share": share}  # fmt: skip
    missing = [w for w, f in share.items() if f < 0.05]
    if missing:  # the other well's lengths, offsets and map were never seen: the prediction does not cover it
        out["warning"] = (f"the calibration bag hardly visits the {' and '.join(missing)} well "
                          f"({', '.join(f'{w} {f:.0%}' for w, f in share.items())} of the camera frames): the "
                          "calibration is extrapolated there and the prediction does not hold in it")  # fmt: skip
    return out


def identifiability_summary(calib: Calibration) -> list[str]:
    """One line per fitted stage: the condition number and the worst-determined parameter."""
    out = []
    stages = []
    if calib.length_map is not None:
        info = calib.length_map.info
        stages += [(f"length map DEA {j + 1}", i) for j, i in enumerate(info.get("identifiability", []))]
        stages += [(f"  {info.get('form', '')} DEA {j + 1}", i)
                   for j, i in enumerate(info.get("identifiability_with_prior", []))]  # fmt: skip
    if calib.kinematics is not None:
        stages += [(f"offsets DEA {j + 1}", i) for j, i in enumerate(calib.kinematics.fit.get("identifiability", []))]
        stages += [(f"  with prior DEA {j + 1}", i)
                   for j, i in enumerate(calib.kinematics.fit.get("identifiability_with_prior", []))]  # fmt: skip
    if calib.dynamics is not None and "identifiability" in calib.dynamics.fit:
        stages.append(("dynamics", calib.dynamics.fit["identifiability"]))
    for name, i in stages:
        worst = max(i["std"], key=lambda k: i["std"][k])
        mc = i["max_correlation"]
        out.append(f"{name:18s} cond {i['condition_number']:9.3g}; largest std {worst} {i['std'][worst]:.3g} "
                   f"{i['units'][worst]}; correlation {mc['between'][0]}-{mc['between'][1]} {mc['value']:+.4f}")  # fmt: skip
    return out


def refusal_reasons(calib: Calibration, data: BagData, dea: DeaEstimates, nominal: TPlatformParams) -> list[str]:
    """Why a calibration must not be used: a fit at its bounds, a non-finite figure, a filter that diverges.

    Each tuned configuration is run over the whole calibration bag; a reset, an abort or a
    non-finite error there means the calibration cannot be trusted on any other bag.
    """
    reasons = []
    try:  # every fitted value in its plausible range (the loader's checks)
        Calibration.from_dict(calib.as_dict(), "the fitted calibration")
    except CalibrationError as exc:
        return [f"a fitted value is implausible ({exc})"]
    if calib.dynamics is not None and calib.dynamics.fit.get("at_bounds"):
        reasons.append(f"the dynamics fit hit its bounds ({', '.join(calib.dynamics.fit['at_bounds'])}): the data "
                       "do not identify them")  # fmt: skip
    c_p = calib.length_map.info.get("parasitic_c_over_c_ref", []) if calib.length_map else []
    if any(not abs(v) < 0.99 * PARASITIC_BOUND for v in c_p):
        reasons.append(f"the length map's parasitic capacitance hit its bound ({', '.join(f'{v:+.3f}' for v in c_p)} "
                       "of C_0): the parasitic form does not fit these data (--length-map-form free)")  # fmt: skip
    figures = [*(calib.length_map.info.get("rms_residual_mm", []) if calib.length_map else []),
               *(calib.kinematics.fit.get("rms_residual_mm", []) if calib.kinematics else [])]  # fmt: skip
    if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in figures):
        reasons.append("a fit residual is not finite")
    problem = pose_problem(data, dea, calib, nominal)
    for e in calib.noise:
        cost = e.info.get("cost_after")
        if not (isinstance(cost, (int, float)) and math.isfinite(cost) and cost < 1e11):
            reasons.append(f"tuning {e.label} found no finite cost ({cost})")
            continue
        err, _track = evaluate_noise(problem, calib.config_with_noise(EkfConfig(estimator=e.estimator,
                                     integrator=e.integrator, rate_hz=e.rate_hz)), max_resets=3)  # fmt: skip
        rms = err["rms"]
        if err["aborted"] or err["resets"] or not all(math.isfinite(v) for v in rms.values()):
            reasons.append(f"the tuned {e.label} filter diverges on its own calibration bag "
                           f"({err['resets']} resets, alpha RMS {rms['alpha_deg']:.3g} deg)")  # fmt: skip
    return reasons
