"""T-Platform parameter sets (thesis Tables B.1 and B.2) as typed, validated, SI objects.

A parameter file is YAML with one ``{value, unit}`` entry per field. The loader
checks that every field is present, that no unknown field is given, that each
unit has the field's dimension, and that lengths, masses and moduli that must
be positive are. Everything inside tplat is SI (m, N, Pa, s, F, V); units only
exist in the files and at the CLI.

The flat vector form (:meth:`TPlatformParams.to_vector`, order
:data:`PARAM_NAMES`) is what the compiled model kernels take.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from tplat_sensing.fileio import read_yaml

__all__ = [
    "PARAM_NAMES",
    "ParameterError",
    "TPlatformParams",
    "load_params",
    "builtin_param_sets",
]


class ParameterError(ValueError):
    """A parameter file or override is malformed; the message names the field."""


# unit string -> (SI factor, dimension)
_UNITS: dict[str, tuple[float, str]] = {
    "m": (1.0, "length"),
    "mm": (1e-3, "length"),
    "um": (1e-6, "length"),
    "m^2": (1.0, "area"),
    "mm^2": (1e-6, "area"),
    "m^4": (1.0, "second_moment"),
    "mm^4": (1e-12, "second_moment"),
    "Pa": (1.0, "pressure"),
    "kPa": (1e3, "pressure"),
    "MPa": (1e6, "pressure"),
    "GPa": (1e9, "pressure"),
    "1": (1.0, "dimensionless"),
    "F/m": (1.0, "permittivity"),
    "pF/m": (1e-12, "permittivity"),
    "Pa s": (1.0, "viscosity"),
    "kPa s": (1e3, "viscosity"),
    "kg": (1.0, "mass"),
    "g": (1e-3, "mass"),
    "kg m^2": (1.0, "inertia"),
    "kg mm^2": (1e-6, "inertia"),
    "N": (1.0, "force"),
    "N/kg": (1.0, "acceleration"),
    "m/s^2": (1.0, "acceleration"),
    "N s/m": (1.0, "linear_damping"),
    "mN s/m": (1e-3, "linear_damping"),
    "kN s/m": (1e3, "linear_damping"),
    "N m s/rad": (1.0, "angular_damping"),
    "mN m s/rad": (1e-3, "angular_damping"),
}

# field -> (dimension, shape, constraint); shape 1 = scalar, 2 = per DEA, 3 = Yeoh triple.
# constraint: "any", "positive", "nonneg", "fraction" (0 < x <= 1)
_FIELDS: dict[str, tuple[str, int, str]] = {
    "a_1": ("length", 1, "any"),
    "a_2": ("length", 1, "any"),
    "b_1": ("length", 1, "any"),
    "b_2": ("length", 1, "any"),
    "v_1": ("length", 1, "any"),
    "v_2": ("length", 1, "any"),
    "w_1": ("length", 1, "any"),
    "w_2": ("length", 1, "any"),
    "l_b": ("length", 1, "positive"),
    "b_top": ("length", 1, "nonneg"),
    "l_cr1": ("length", 1, "nonneg"),
    "l_cr2": ("length", 1, "nonneg"),
    "A": ("area", 1, "positive"),
    "I": ("second_moment", 1, "positive"),
    "E": ("pressure", 1, "positive"),
    "C_1h": ("pressure", 3, "any"),
    "C_2h": ("pressure", 3, "any"),
    "L_1": ("length", 2, "positive"),
    "L_3": ("length", 2, "positive"),
    "R_i": ("length", 2, "nonneg"),
    "R_o": ("length", 2, "positive"),
    "alpha_e": ("dimensionless", 2, "fraction"),
    "eta_b": ("dimensionless", 1, "fraction"),
    "eps_0": ("permittivity", 1, "positive"),
    "eps_r": ("dimensionless", 1, "positive"),
    "eta_h": ("viscosity", 2, "nonneg"),
    "m_H": ("mass", 1, "positive"),
    "J_H": ("inertia", 1, "positive"),
    "tau_y": ("force", 1, "any"),
    "g": ("acceleration", 1, "nonneg"),
    "d_x": ("linear_damping", 1, "nonneg"),
    "d_y": ("linear_damping", 1, "nonneg"),
    "d_alpha": ("angular_damping", 1, "nonneg"),
}

#: Order of the flat parameter vector taken by the compiled kernels.
PARAM_NAMES: tuple[str, ...] = (
    "a_1", "a_2", "b_1", "b_2", "v_1", "v_2", "w_1", "w_2",
    "l_b", "b_top", "l_cr1", "l_cr2", "A", "I", "E",
    "C_11", "C_12", "C_13", "C_21", "C_22", "C_23",
    "L_1_1", "L_1_2", "L_3_1", "L_3_2", "R_i_1", "R_i_2", "R_o_1", "R_o_2",
    "alpha_e_1", "alpha_e_2", "eta_b", "eps_0", "eps_r", "eta_1", "eta_2",
    "m_H", "J_H", "tau_y", "g", "d_x", "d_y", "d_alpha",
)  # fmt: skip


@dataclass(frozen=True)
class TPlatformParams:
    """All T-Platform model parameters in SI units (thesis Tables B.1/B.2).

    Per-DEA quantities are pairs ``(left DEA 1, right DEA 2)``; Yeoh
    coefficients are triples ``(C_j1, C_j2, C_j3)`` in Pa, eq. (3.38)/(4.13).
    ``eta_h`` is the DEA viscous coefficient eta_j of the damping (4.15).
    """

    a_1: float
    a_2: float
    b_1: float
    b_2: float
    v_1: float
    v_2: float
    w_1: float
    w_2: float
    l_b: float
    b_top: float
    l_cr1: float
    l_cr2: float
    A: float
    I: float
    E: float
    C_1h: tuple[float, float, float]
    C_2h: tuple[float, float, float]
    L_1: tuple[float, float]
    L_3: tuple[float, float]
    R_i: tuple[float, float]
    R_o: tuple[float, float]
    alpha_e: tuple[float, float]
    eta_b: float
    eps_0: float
    eps_r: float
    eta_h: tuple[float, float]
    m_H: float
    J_H: float
    tau_y: float
    g: float
    d_x: float
    d_y: float
    d_alpha: float
    name: str = "custom"

    def __post_init__(self) -> None:
        for field, (_dim, shape, constraint) in _FIELDS.items():
            value = getattr(self, field)
            values = (value,) if shape == 1 else tuple(value)
            if len(values) != shape:
                raise ParameterError(f"{field}: expected {shape} values, got {len(values)}")
            for v in values:
                _check_constraint(field, float(v), constraint)
        for j in range(2):
            if self.R_o[j] <= self.R_i[j]:
                raise ParameterError(
                    f"R_o: outer radius of DEA {j + 1} ({self.R_o[j]} m) must exceed R_i ({self.R_i[j]} m)"
                )

    # -- derived quantities -------------------------------------------------
    @property
    def yeoh(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Yeoh coefficients per DEA, ``yeoh[j][h-1] = C_{j h}`` [Pa]."""
        return (self.C_1h, self.C_2h)

    def dea_area(self, j: int) -> float:
        """Undeformed cross-section pi (R_o^2 - R_i^2) of DEA j (0-based) [m^2]."""
        return math.pi * (self.R_o[j] ** 2 - self.R_i[j] ** 2)

    def dea_c0(self, j: int) -> float:
        """Undeformed capacitance C_0 of DEA j, eq. (3.57) with eta_b from (3.27) [F]."""
        return (
            self.eps_0 * self.eps_r * self.alpha_e[j] * self.eta_b
            * self.dea_area(j) * self.L_1[j] / self.L_3[j] ** 2
        )  # fmt: skip

    def gamma_e(self, j: int) -> float:
        """Electrostatic force gain gamma_ej = C_0j / (2 L_1j), eq. (4.18) with eta_b [N/V^2]."""
        return self.dea_c0(j) / (2.0 * self.L_1[j])

    def to_vector(self) -> Any:
        """Flat float64 vector in the order of :data:`PARAM_NAMES` (for the kernels)."""
        import numpy as np

        flat = [
            self.a_1, self.a_2, self.b_1, self.b_2, self.v_1, self.v_2, self.w_1, self.w_2,
            self.l_b, self.b_top, self.l_cr1, self.l_cr2, self.A, self.I, self.E,
            *self.C_1h, *self.C_2h,
            *self.L_1, *self.L_3, *self.R_i, *self.R_o, *self.alpha_e,
            self.eta_b, self.eps_0, self.eps_r, *self.eta_h,
            self.m_H, self.J_H, self.tau_y, self.g, self.d_x, self.d_y, self.d_alpha,
        ]  # fmt: skip
        vec = np.asarray(flat, dtype=np.float64)
        assert vec.shape == (len(PARAM_NAMES),)
        return vec

    def replace(self, **changes: Any) -> TPlatformParams:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def with_overrides(self, overrides: Mapping[str, str | float]) -> TPlatformParams:
        """Apply ``NAME=VALUE`` style overrides given in SI units.

        Scalars take a number; per-DEA and Yeoh fields take one number for all
        entries or a comma-separated list; a single entry of a per-DEA field is
        addressed as ``L_1[0]``. Unknown names raise :class:`ParameterError`.
        """
        changes: dict[str, Any] = {}
        for key, raw in overrides.items():
            name, index = key, None
            if key.endswith("]") and "[" in key:
                name, idx = key[:-1].split("[", 1)
                try:
                    index = int(idx)
                except ValueError:
                    raise ParameterError(f"{key}: the index must be an integer (e.g. {name}[0])") from None
            if name not in _FIELDS:
                raise ParameterError(f"{name}: unknown parameter (known: {', '.join(_FIELDS)})")
            _dim, shape, _c = _FIELDS[name]
            parts = _parse_override_values(name, raw)
            current = changes.get(name, getattr(self, name))
            if shape == 1:
                if len(parts) != 1 or index is not None:
                    raise ParameterError(f"{name}: scalar parameter takes one value")
                changes[name] = parts[0]
            else:
                values = list(current)
                if index is not None:
                    if not 0 <= index < shape or len(parts) != 1:
                        raise ParameterError(f"{name}[{index}]: index out of range 0..{shape - 1}")
                    values[index] = parts[0]
                elif len(parts) == 1:
                    values = parts * shape
                elif len(parts) == shape:
                    values = parts
                else:
                    raise ParameterError(f"{name}: expected 1 or {shape} values, got {len(parts)}")
                changes[name] = tuple(values)
        return self.replace(**changes)

    def symmetric(self, side: int) -> TPlatformParams:
        """Both DEA sides set to the values of ``side`` (0 = left, 1 = right).

        Used for the bistability checks (b) and (c) of sec. 4.2.1, which assumes a
        symmetric system while Table B.2 is not.
        """
        s = side
        pair = lambda t: (t[s], t[s])  # noqa: E731
        yeoh = self.C_1h if s == 0 else self.C_2h
        lcr = self.l_cr1 if s == 0 else self.l_cr2
        a = self.a_1 if s == 0 else self.a_2
        b = self.b_1 if s == 0 else self.b_2
        v = self.v_1 if s == 0 else self.v_2
        w = self.w_1 if s == 0 else self.w_2
        return self.replace(
            a_1=a, a_2=a, b_1=b, b_2=b, v_1=v, v_2=v, w_1=w, w_2=w,
            l_cr1=lcr, l_cr2=lcr, C_1h=yeoh, C_2h=yeoh,
            L_1=pair(self.L_1), L_3=pair(self.L_3), R_i=pair(self.R_i), R_o=pair(self.R_o),
            alpha_e=pair(self.alpha_e), eta_h=pair(self.eta_h),
            name=f"{self.name}-sym-{'left' if s == 0 else 'right'}",
        )  # fmt: skip

    def as_si_dict(self) -> dict[str, Any]:
        """Plain dict of the fields (SI), e.g. for JSON output."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out


def _parse_override_values(name: str, raw: str | float) -> list[float]:
    """Numbers of an override value: SI by default, or with a unit suffix of the field's dimension.

    ``"2.74e-3"``, ``"2.74mm"``, ``"380,84,-51.7 kPa"``.
    """
    if not isinstance(raw, str):
        return [float(raw)]
    text = raw.strip()
    factor = 1.0
    for unit in sorted(_UNITS, key=len, reverse=True):
        if unit != "1" and text.endswith(unit) and not text[: -len(unit)].rstrip().endswith(("e", "E")):
            head = text[: -len(unit)].rstrip()
            try:
                [float(x) for x in head.split(",")]
            except ValueError:
                continue
            unit_factor, unit_dim = _UNITS[unit]
            if unit_dim != _FIELDS[name][0]:
                raise ParameterError(f"{name}: unit {unit!r} is a {unit_dim}, but {name} is a {_FIELDS[name][0]}")
            factor, text = unit_factor, head
            break
    try:
        return [float(x) * factor for x in text.split(",")]
    except ValueError as exc:
        raise ParameterError(f"{name}: cannot read {raw!r} as number(s)") from exc


#: Largest magnitude a value of each dimension may have: far beyond any soft robot of this kind,
#: but small enough that the models stay finite (``--set l_cr1=1e300`` is refused here, not by LAPACK).
_MAGNITUDE: dict[str, float] = {
    "length": 1.0, "area": 1e-2, "second_moment": 1e-6, "pressure": 1e12, "dimensionless": 1e3,
    "permittivity": 1e-6, "viscosity": 1e6, "mass": 100.0, "inertia": 10.0, "force": 1e4, "acceleration": 100.0,
    "linear_damping": 1e4, "angular_damping": 1e2,
}  # fmt: skip


def _check_constraint(field: str, value: float, constraint: str) -> None:
    if not math.isfinite(value):
        raise ParameterError(f"{field}: value {value!r} is not finite")
    dim = _FIELDS[field][0]
    if abs(value) > _MAGNITUDE.get(dim, math.inf):
        raise ParameterError(
            f"{field}: {value:g} is beyond the plausible range of a {dim} (|x| <= {_MAGNITUDE[dim]:g} SI)"
        )
    if constraint == "positive" and value <= 0:
        raise ParameterError(f"{field}: must be positive, got {value}")
    if constraint == "nonneg" and value < 0:
        raise ParameterError(f"{field}: must not be negative, got {value}")
    if constraint == "fraction" and not 0 < value <= 1:
        raise ParameterError(f"{field}: must lie in (0, 1], got {value}")


def _convert_entry(field: str, entry: Any) -> float | tuple[float, ...]:
    dim, shape, _constraint = _FIELDS[field]
    if not isinstance(entry, Mapping) or "value" not in entry or "unit" not in entry:
        raise ParameterError(f"{field}: expected a mapping {{value: ..., unit: ...}}, got {entry!r}")
    unit = str(entry["unit"]).strip()
    if unit not in _UNITS:
        raise ParameterError(f"{field}: unknown unit {unit!r} (expected a {dim} unit)")
    factor, unit_dim = _UNITS[unit]
    if unit_dim != dim:
        raise ParameterError(f"{field}: unit {unit!r} is a {unit_dim}, but {field} is a {dim}")
    raw = entry["value"]
    values = list(raw) if isinstance(raw, list | tuple) else [raw]
    try:
        si = [float(v) * factor for v in values]
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{field}: value {raw!r} is not a number") from exc
    if shape == 1:
        if len(si) != 1:
            raise ParameterError(f"{field}: expected one value, got {len(si)}")
        return si[0]
    if len(si) == 1 and shape == 2:
        si = si * 2  # one value for both DEAs
    if len(si) != shape:
        raise ParameterError(f"{field}: expected {shape} values, got {len(si)}")
    return tuple(si)


def params_from_mapping(data: Mapping[str, Any], *, source: str = "<mapping>") -> TPlatformParams:
    """Build :class:`TPlatformParams` from a parsed parameter file."""
    if not isinstance(data, Mapping) or "parameters" not in data:
        raise ParameterError(f"{source}: missing top-level 'parameters' mapping")
    entries = data["parameters"]
    if not isinstance(entries, Mapping):
        raise ParameterError(f"{source}: 'parameters' must be a mapping")
    missing = [f for f in _FIELDS if f not in entries]
    if missing:
        raise ParameterError(f"{source}: missing field(s): {', '.join(missing)}")
    unknown = [f for f in entries if f not in _FIELDS]
    if unknown:
        raise ParameterError(f"{source}: unknown field(s): {', '.join(map(str, unknown))}")
    kwargs = {f: _convert_entry(f, entries[f]) for f in _FIELDS}
    return TPlatformParams(**kwargs, name=str(data.get("name", Path(source).stem)))


def builtin_param_sets() -> tuple[str, ...]:
    """Names of the parameter sets shipped with tplat."""
    return ("gena", "genb")


def load_params(name_or_path: str | Path = "genb") -> TPlatformParams:
    """Load a built-in parameter set (``"gena"``, ``"genb"``) or a YAML file path."""
    key = str(name_or_path).lower().replace(".", "").replace(" ", "").replace("_", "")
    files = {"gena": "gen_a.yaml", "genb": "gen_b.yaml"}
    if key in files:
        text = resources.files("tplat_sensing.data").joinpath(files[key]).read_text()
        source = files[key]
    else:
        path = Path(name_or_path)
        if not path.is_file():
            raise ParameterError(
                f"{name_or_path}: neither a built-in parameter set ({', '.join(builtin_param_sets())}) nor a file"
            )
        text, source = path.read_text(), str(path)
    try:
        data = read_yaml(text)
    except yaml.YAMLError as exc:
        raise ParameterError(f"{source}: not valid YAML: {exc}") from exc
    return params_from_mapping(data, source=source)
