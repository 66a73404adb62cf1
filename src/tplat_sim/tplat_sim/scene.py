"""Scenes: what the simulated rig does in one experiment (YAML), and the voltage programs.

A scene names its duration, parameter set, plant mismatch, the voltage program
of each DEA (or one scalar Delta v program, eq. (4.29)), external disturbances
on the top plate, the noise of the sensors, and which components and outputs it
needs. Built-in scenes live in ``tplat_sim/scenes/*.yaml``; every command that
takes a scene accepts a built-in name or a path.

Program types (all voltages in V, times in s, frequencies in Hz):

* ``constant``: ``value``
* ``sine``: ``offset + amplitude sin(2 pi frequency t + phase)``
* ``multisine``: ``offset + sum_k amplitude_k sin(2 pi frequency_k t + phase_k)``
* ``steps``: piecewise constant, ``times`` (start of each level) and ``values``
* ``ramp``: piecewise linear through ``times`` / ``values``

A ``dv`` program is a scalar Delta v_DE mapped to the DEAs by (4.29): positive
values drive DEA 1, negative values DEA 2. Programs are clamped to the amplifier
range by the amplifier model, not here.

A ``sequence`` runs programs one after the other, each on its own clock from 0:
``program: {sequence: [{duration: 20, dv: {...}}, {duration: 10, dea1: {...}, dea2: {...}}]}``.
Each segment takes a ``dv`` program or ``dea1``/``dea2`` programs (a missing one is 0 V);
after the last segment both DEAs are at 0 V. The ``calibration`` scene is one.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from tplat_sensing.fileio import read_yaml
from tplat_sensing.params import ParameterError, load_params
from tplat_sim import rig_config
from tplat_sim.rig_config import PUSH_FORCE_LIMIT, PUSH_MOMENT_LIMIT, SceneError, check_range

F64 = NDArray[np.float64]

__all__ = ["SceneError", "Program", "Push", "Scene", "load_scene", "builtin_scenes"]


@dataclass(frozen=True)
class Program:
    """One voltage program, evaluated vectorized over time."""

    kind: str
    spec: dict[str, Any]

    def __post_init__(self) -> None:
        need = {
            "constant": ("value",),
            "sine": ("amplitude", "frequency"),
            "multisine": ("amplitudes", "frequencies"),
            "steps": ("times", "values"),
            "ramp": ("times", "values"),
        }
        if self.kind not in need:
            raise SceneError(f"program type {self.kind!r} unknown (known: {', '.join(need)})")
        missing = [k for k in need[self.kind] if k not in self.spec]
        if missing:
            raise SceneError(f"program {self.kind}: missing {', '.join(missing)}")
        lists = {"multisine": ("amplitudes", "frequencies", "phases"), "steps": ("times", "values"),
                 "ramp": ("times", "values")}.get(self.kind, ())  # fmt: skip
        for key, val in self.spec.items():  # every number finite: 'value: lots' fails here, not mid-run
            if key in lists:
                if not isinstance(val, (list, tuple)):
                    raise SceneError(f"program {self.kind}: {key}: expected a list of numbers, got {val!r}")
                for i, x in enumerate(val):
                    check_range(f"program {self.kind}: {key}[{i}]", x, -1e6, 1e6)
            else:
                check_range(f"program {self.kind}: {key}", val, -1e6, 1e6)
        lists = [k for k in ("amplitudes", "frequencies", "phases") if k in self.spec]
        if len({len(self.spec[k]) for k in lists if isinstance(self.spec[k], (list, tuple))}) > 1:
            raise SceneError(f"program {self.kind}: {', '.join(lists)} must have the same length")
        if self.kind in ("steps", "ramp"):
            t = np.asarray(self.spec["times"], float)
            if len(t) != len(self.spec["values"]) or len(t) == 0 or np.any(np.diff(t) <= 0):
                raise SceneError(f"program {self.kind}: times must increase and match values in length")

    def __call__(self, t: F64) -> F64:
        t = np.asarray(t, float)
        s = self.spec
        if self.kind == "constant":
            return np.full_like(t, float(s["value"]))
        if self.kind == "sine":
            return float(s.get("offset", 0.0)) + float(s["amplitude"]) * np.sin(
                2 * math.pi * float(s["frequency"]) * t + float(s.get("phase", 0.0))
            )
        if self.kind == "multisine":
            out = np.full_like(t, float(s.get("offset", 0.0)))
            phases = s.get("phases", [0.0] * len(s["amplitudes"]))
            for a, f, ph in zip(s["amplitudes"], s["frequencies"], phases, strict=True):
                out += float(a) * np.sin(2 * math.pi * float(f) * t + float(ph))
            if "clip" in s:
                out = np.clip(out, -float(s["clip"]), float(s["clip"]))
            return out
        times = np.asarray(s["times"], float)
        values = np.asarray(s["values"], float)
        if self.kind == "steps":
            idx = np.searchsorted(times, t, side="right") - 1
            return np.where(idx >= 0, values[np.clip(idx, 0, None)], 0.0)
        return np.interp(t, times, values)


def _program(entry: Any, where: str) -> Program:
    if not isinstance(entry, dict) or "type" not in entry:
        raise SceneError(f"{where}: expected a mapping with 'type'")
    spec = {k: v for k, v in entry.items() if k != "type"}
    try:
        return Program(str(entry["type"]), spec)
    except SceneError as exc:
        raise SceneError(f"{where}: {exc}") from None


@dataclass(frozen=True)
class Push:
    """A tool pushing the top plate: a raised-cosine pulse of force and moment."""

    start: float  # [s]
    duration: float  # [s]
    force_x: float  # [N] peak horizontal force at the centre of mass
    force_y: float = 0.0  # [N]
    moment: float = 0.0  # [N m] peak moment about z

    def __call__(self, t: F64) -> F64:
        """Generalized force w(t) = [F_x, F_y, M_z], shape (len(t), 3)."""
        tau = (np.asarray(t, float) - self.start) / self.duration
        shape = np.where((tau >= 0) & (tau <= 1), 0.5 * (1 - np.cos(2 * math.pi * tau)), 0.0)
        return np.column_stack([self.force_x * shape, self.force_y * shape, self.moment * shape])


@dataclass(frozen=True)
class Scene:
    """A parsed scene (see the module docstring and ``scenes/*.yaml``)."""

    name: str
    description: str
    duration: float
    params: str
    dea1: Program
    dea2: Program
    pushes: tuple[Push, ...] = ()
    mismatch: dict[str, float] = field(default_factory=dict)
    amplifier: dict[str, Any] = field(default_factory=dict)
    electrical: dict[str, Any] = field(default_factory=dict)
    adc: dict[str, Any] = field(default_factory=dict)
    camera: dict[str, Any] = field(default_factory=dict)
    outputs: tuple[str, ...] = ("amplifier", "camera", "ground_truth")
    initial_well: str = "positive"
    fidelity: rig_config.FidelityConfig = field(default_factory=lambda: rig_config.fidelity_from(None))
    raw: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)

    def voltages(self, t: F64) -> F64:
        """Programmed DEA voltages at times t, shape (len(t), 2) [V] (before the amplifier)."""
        return np.column_stack([self.dea1(t), self.dea2(t)])

    def external_force(self, t: F64) -> F64 | None:
        """w(t) of all pushes, shape (len(t), 3), or None when the scene has no disturbance."""
        if not self.pushes:
            return None
        return np.sum([p(t) for p in self.pushes], axis=0)

    @property
    def needs_electrical(self) -> bool:
        return "amplifier" in self.outputs

    @property
    def needs_camera(self) -> bool:
        return "camera" in self.outputs

    def with_duration(self, duration: float) -> Scene:
        if not duration > 0:
            raise SceneError(f"duration must be positive, got {duration}")
        return Scene(**{**self.__dict__, "duration": float(duration)})

    def with_fidelity(self, level: str | dict[str, Any]) -> Scene:
        """The scene on a rig of another fidelity (``--fidelity``); the raw mapping records it."""
        cfg = rig_config.fidelity_from(level)
        return Scene(**{**self.__dict__, "fidelity": cfg, "raw": {**self.raw, "fidelity": level}})


_KNOWN_KEYS = {"name", "description", "duration", "params", "program", "disturbances", "mismatch", "amplifier",
               "electrical", "adc", "camera", "outputs", "initial_well", "fidelity"}  # fmt: skip
_OUTPUTS = {"amplifier", "camera", "ground_truth"}


def scene_from_mapping(data: dict[str, Any], source: str = "<scene>") -> Scene:
    """Validate and build a :class:`Scene` from parsed YAML."""
    if not isinstance(data, dict):
        raise SceneError(f"{source}: a scene is a YAML mapping")
    unknown = set(data) - _KNOWN_KEYS
    if unknown:
        raise SceneError(f"{source}: unknown key(s): {', '.join(sorted(unknown))}")
    for key in ("name", "duration", "program"):
        if key not in data:
            raise SceneError(f"{source}: missing '{key}'")
    try:
        duration = float(data["duration"])
    except (TypeError, ValueError):
        raise SceneError(f"{source}: duration: not a number: {data['duration']!r}") from None
    if not duration > 0 or not math.isfinite(duration):
        raise SceneError(f"{source}: duration must be positive, got {duration}")
    prog = data["program"]
    if isinstance(prog, dict) and set(prog) == {"sequence"}:
        dea1, dea2 = _sequence(prog["sequence"], f"{source}: program.sequence")
    else:
        dea1, dea2 = _dea_programs(prog, f"{source}: program")
    pushes = []
    for i, d in enumerate(data.get("disturbances") or []):
        if not isinstance(d, dict) or d.get("type") != "push":
            raise SceneError(f"{source}: disturbances[{i}]: only type 'push' is supported")
        where = f"{source}: disturbances[{i}]"
        unknown = set(d) - {"type", "start", "duration", "force_x", "force_y", "moment"}
        if unknown or "start" not in d or "duration" not in d:
            raise SceneError(f"{where}: a push takes start, duration, force_x, force_y, moment"
                             + (f" (unknown: {', '.join(sorted(unknown))})" if unknown else ""))  # fmt: skip
        pushes.append(Push(check_range(f"{where}.start", d["start"], 0.0, 1e6),
                           check_range(f"{where}.duration", d["duration"], 0.0, 1e6, lo_open=True),
                           check_range(f"{where}.force_x", d.get("force_x", 0.0), -PUSH_FORCE_LIMIT, PUSH_FORCE_LIMIT),
                           check_range(f"{where}.force_y", d.get("force_y", 0.0), -PUSH_FORCE_LIMIT, PUSH_FORCE_LIMIT),
                           check_range(f"{where}.moment", d.get("moment", 0.0), -PUSH_MOMENT_LIMIT,
                                       PUSH_MOMENT_LIMIT)))  # fmt: skip
    outputs = data.get("outputs", ("amplifier", "camera", "ground_truth"))
    if not isinstance(outputs, (list, tuple)) or not all(isinstance(o, str) for o in outputs):
        raise SceneError(f"{source}: outputs: expected a list of names ({', '.join(sorted(_OUTPUTS))})")
    outputs = tuple(outputs)
    bad = set(outputs) - _OUTPUTS
    if bad:
        raise SceneError(
            f"{source}: outputs: unknown {', '.join(map(repr, sorted(bad)))} (known: {', '.join(sorted(_OUTPUTS))})"
        )
    params = data.get("params", "genb")
    try:  # the parameter set must load now, not when the simulator starts
        load_params(str(params))
    except ParameterError:
        raise SceneError(f"{source}: params: {str(params)!r} is neither a built-in parameter set nor a "
                         "loadable parameter file") from None  # fmt: skip
    well = str(data.get("initial_well", "positive"))
    if well not in ("positive", "negative"):
        raise SceneError(f"{source}: initial_well must be 'positive' or 'negative'")
    sections = {}
    for key in ("mismatch", "amplifier", "electrical", "adc", "camera"):
        val = data.get(key) or {}
        if not isinstance(val, dict):
            raise SceneError(f"{source}: {key}: expected a mapping")
        sections[key] = dict(val)
    # the hardware sections are checked now, against the rig's hard limits, before any work starts
    for key, cls in (("amplifier", rig_config.AmplifierConfig), ("electrical", rig_config.ElectricalConfig),
                     ("adc", rig_config.AdcConfig), ("camera", rig_config.CameraConfig),
                     ("mismatch", rig_config.MismatchConfig)):  # fmt: skip
        rig_config.from_dict(cls, sections[key], f"{source}: {key}")
    fidelity = rig_config.fidelity_from(data.get("fidelity"), f"{source}: fidelity")
    return Scene(
        name=str(data["name"]), description=str(data.get("description", "")), duration=duration,
        params=str(params), dea1=dea1, dea2=dea2, pushes=tuple(pushes),
        outputs=outputs, initial_well=well, fidelity=fidelity, raw=copy.deepcopy(data), **sections,
    )  # fmt: skip


def _dea_programs(prog: Any, where: str) -> tuple[Program, Program]:
    """The two DEAs' programs of a ``dv`` or ``dea1``/``dea2`` mapping."""
    if not isinstance(prog, dict):
        raise SceneError(f"{where}: expected a mapping with 'dv' or 'dea1'/'dea2' (or 'sequence')")
    unknown = set(prog) - {"dv", "dea1", "dea2"}
    if unknown or ("dv" in prog and len(prog) > 1):
        raise SceneError(f"{where}: takes either 'dv' or 'dea1'/'dea2'"
                         + (f" (unknown: {', '.join(sorted(map(str, unknown)))})" if unknown else ""))  # fmt: skip
    if "dv" in prog:
        dv = _program(prog["dv"], f"{where}.dv")
        return _DvSide(dv, +1), _DvSide(dv, -1)
    zero = {"type": "constant", "value": 0.0}
    return _program(prog.get("dea1", zero), f"{where}.dea1"), _program(prog.get("dea2", zero), f"{where}.dea2")


def _sequence(entries: Any, where: str) -> tuple[Program, Program]:
    """The two DEAs' programs of a ``sequence`` of segments (module docstring)."""
    if not isinstance(entries, list) or not entries:
        raise SceneError(f"{where}: expected a non-empty list of segments")
    segs1, segs2, start = [], [], 0.0
    for i, seg in enumerate(entries):
        w = f"{where}[{i}]"
        if not isinstance(seg, dict) or "duration" not in seg:
            raise SceneError(f"{w}: a segment is a mapping with 'duration' and 'dv' or 'dea1'/'dea2'")
        d = check_range(f"{w}.duration", seg["duration"], 0.0, 1e6, lo_open=True)
        p1, p2 = _dea_programs({k: v for k, v in seg.items() if k != "duration"}, w)
        segs1.append((start, start + d, p1))
        segs2.append((start, start + d, p2))
        start += d
    return _Sequence(tuple(segs1)), _Sequence(tuple(segs2))


class _Sequence(Program):
    """One DEA's programs of a ``sequence``: (start, end, program) segments, each on its own clock; 0 V after."""

    def __init__(self, segments: tuple[tuple[float, float, Program], ...]) -> None:
        object.__setattr__(self, "kind", "sequence")
        object.__setattr__(self, "spec", {"segments": segments})

    def __call__(self, t: F64) -> F64:
        t = np.asarray(t, float)
        out = np.zeros_like(t)
        for start, end, prog in self.spec["segments"]:
            sel = (t >= start) & (t < end)
            if sel.any():
                out[sel] = prog(t[sel] - start)
        return out


class _DvSide(Program):
    """One DEA's share of a scalar Delta v program, eq. (4.29)."""

    def __init__(self, dv: Program, sign: int) -> None:
        object.__setattr__(self, "kind", "dv")
        object.__setattr__(self, "spec", {"dv": dv, "sign": sign})

    def __call__(self, t: F64) -> F64:
        v = self.spec["dv"](t) * self.spec["sign"]
        return np.maximum(v, 0.0)


def builtin_scenes() -> tuple[str, ...]:
    """Names of the built-in scenes."""
    files = resources.files("tplat_sim.scenes")
    return tuple(sorted(p.name[:-5] for p in files.iterdir() if p.name.endswith(".yaml")))


def control_plant_scene(name: str, fidelity: str | None = None) -> Scene:
    """The plant side of a closed-loop control scene (``track_steps``, ``track_sine``, ``hold_under_push``
    of :data:`tplat_sensing.control.CONTROL_SCENES`): the ``steps`` rig, 0 V until the controller
    commands, the scene's pushes, amplifier, camera and ground truth."""
    from tplat_sensing.control import CONTROL_SCENES, DV_RATE_MAX

    cs = CONTROL_SCENES[name]
    raw = {**load_scene("steps").raw, "name": cs.name, "description": f"closed-loop scene {cs.name}",
           "duration": cs.duration, "program": {"dv": {"type": "constant", "value": 0.0}},
           "disturbances": [{"type": "push", **p} for p in cs.pushes],
           "outputs": ["amplifier", "camera", "ground_truth"]}  # fmt: skip
    # the amplifier's own slew limit at the controller's (control.DV_RATE_MAX): live, commands reach it in
    # bursts after a stall of a node, and only a limit in the power stage keeps those from being voltage steps
    raw["amplifier"] = {**raw.get("amplifier", {}), "slew_rate": DV_RATE_MAX}
    if fidelity:
        raw["fidelity"] = fidelity
    return scene_from_mapping(raw, f"<{cs.name}>")


def load_scene(name_or_path: str | Path) -> Scene:
    """A built-in scene by name (``sine``, ``steps``, ..., or a control scene's plant side) or a scene YAML file."""
    from tplat_sensing.control import CONTROL_SCENES

    key = str(name_or_path)
    if key in CONTROL_SCENES and not Path(key).is_file():
        return control_plant_scene(key)
    if key in builtin_scenes():
        text = resources.files("tplat_sim.scenes").joinpath(f"{key}.yaml").read_text()
        source = f"{key}.yaml"
    else:
        path = Path(key)
        if not path.is_file():
            raise SceneError(f"{key}: neither a built-in scene ({', '.join(builtin_scenes())}) nor a file")
        text, source = path.read_text(), str(path)
    try:
        data = read_yaml(text)
    except yaml.YAMLError as exc:
        raise SceneError(f"{source}: not valid YAML: {' '.join(str(exc).split())}") from None
    return scene_from_mapping(data, source)
