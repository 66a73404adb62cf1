"""The simulated rig's hardware settings, checked against the hardware's hard limits.

A scene may set each section (``amplifier``, ``electrical``, ``adc``, ``camera``,
``mismatch``), but never beyond what the rig's hardware can do. The limits are module
constants, not scene values: a scene, a parameter or a message cannot lift them. The
amplifier's 0..3 kV is also what ``tplat_msgs/VoltageCommand`` promises. Every value must be
a finite number in its range; :class:`SceneError` names the section and the field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

__all__ = ["SceneError", "AmplifierConfig", "ElectricalConfig", "AdcConfig", "CameraConfig", "MismatchConfig",
           "FidelityConfig", "fidelity_from", "FIDELITY_LEVELS", "DEFAULT_FIDELITY", "BACKBONES",
           "ELASTICA_EI_SCALE",
           "V_LIMIT", "SLEW_RATE_LIMIT", "BANDWIDTH_LIMIT_HZ", "PUSH_FORCE_LIMIT", "PUSH_MOMENT_LIMIT",
           "from_dict", "check_range"]  # fmt: skip

#: [V] the HV amplifiers' output range is 0 .. V_LIMIT (Hivolt HA3B3-like; VoltageCommand.msg)
V_LIMIT = 3000.0
#: [V/s] fastest slew rate a scene may ask of the amplifier model
SLEW_RATE_LIMIT = 1.0e7
#: [Hz] widest actuation bandwidth: below the 5 kHz Nyquist frequency of the 10 kHz ADC
BANDWIDTH_LIMIT_HZ = 5000.0
#: [V] largest sensing injection amplitude (the thesis uses 100 V)
INJECTION_LIMIT = 1000.0
#: [N], [N m] largest push of the top plate a scene may apply: about 10x the force that flips
#: the platform (0.1 N, scenes/manual_pushing.yaml); 1e6 N made the ground truth NaN
PUSH_FORCE_LIMIT = 2.0
PUSH_MOMENT_LIMIT = 0.2
#: [Hz] the ADC rate of the thesis' rig; the estimators and the bag layout assume it
ADC_RATE = 10_000.0


class SceneError(ValueError):
    """A scene file is malformed or out of range; the message names the entry."""

    exit_status = 2  # a usage error (tplat_sensing.cli.common.exit_status)


def check_range(where: str, value: Any, lo: float, hi: float, *, lo_open: bool = False) -> float:
    """A finite number in [lo, hi] (or (lo, hi]); raises SceneError naming ``where``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SceneError(f"{where}: expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v > hi or v < lo or (lo_open and v == lo):
        raise SceneError(f"{where}: {v:g} is outside {'(' if lo_open else '['}{lo:g}, {hi:g}]")
    return v


def from_dict(cls: type, data: dict[str, Any], where: str) -> Any:
    """Build a config dataclass from a scene section; unknown keys and bad values are SceneErrors."""
    names = {f.name for f in fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise SceneError(f"{where}: unknown key(s): {', '.join(sorted(unknown))} (known: {', '.join(sorted(names))})")
    kwargs = {}
    for k, v in data.items():
        kwargs[k] = tuple(tuple(x) if isinstance(x, list) else x for x in v) if isinstance(v, list) else v
    try:
        return cls(**kwargs)
    except SceneError as exc:
        raise SceneError(f"{where}.{exc}") from None
    except (TypeError, ValueError) as exc:
        raise SceneError(f"{where}: {exc}") from None


@dataclass(frozen=True)
class AmplifierConfig:
    """HV amplifier per channel (Hivolt HA3B3-like; slew rate and bandwidth are assumptions)."""

    v_min: float = 0.0  # [V] lowest accepted command
    v_max: float = 3000.0  # [V] highest accepted command (at most V_LIMIT)
    slew_rate: float = 2.0e5  # [V/s] output slew-rate limit (3 kV in 15 ms)
    bandwidth_hz: float = 500.0  # [Hz] first-order bandwidth of the actuation path
    injection_amplitude: float = 100.0  # [V] sensing sine added at the output (sec. 5.2.1)
    injection_frequency: float = 1000.0  # [Hz]
    injection_off: tuple[tuple[float, float], ...] = ()  # [s] intervals with the injection switched off
    command_timeout: float = 0.25  # [s] live commands older than this are stale: ramp to v_min

    def __post_init__(self) -> None:
        check_range("v_min", self.v_min, 0.0, V_LIMIT)
        check_range("v_max", self.v_max, 0.0, V_LIMIT, lo_open=True)
        if not self.v_min < self.v_max:
            raise SceneError(f"v_min: need v_min < v_max, got {self.v_min:g} and {self.v_max:g}")
        check_range("slew_rate", self.slew_rate, 0.0, SLEW_RATE_LIMIT, lo_open=True)
        check_range("bandwidth_hz", self.bandwidth_hz, 0.0, BANDWIDTH_LIMIT_HZ, lo_open=True)
        check_range("injection_amplitude", self.injection_amplitude, 0.0, INJECTION_LIMIT)
        check_range("injection_frequency", self.injection_frequency, 0.0, ADC_RATE / 2, lo_open=True)
        check_range("command_timeout", self.command_timeout, 0.0, 60.0, lo_open=True)
        for i, iv in enumerate(self.injection_off):
            if not isinstance(iv, tuple) or len(iv) != 2:
                raise SceneError(f"injection_off[{i}]: expected [start, end] in seconds, got {iv!r}")
            a = check_range(f"injection_off[{i}]", iv[0], 0.0, math.inf)
            check_range(f"injection_off[{i}]", iv[1], a, math.inf)


@dataclass(frozen=True)
class ElectricalConfig:
    """DEA circuit of Fig. 5.2a per channel."""

    series_resistance: tuple[float, float] = (2000.0, 2000.0)  # [Ohm] R_s
    leakage_resistance: float | None = None  # [Ohm] R_l; None = no leakage
    # kappa(v) = sum_n c_n (v / v_ref)^n, n = 1..3: relative deviation of C from (3.57)
    cap_deviation: tuple[float, float, float] = (0.0, 0.02, 0.0)
    cap_deviation_vref: float = 3000.0  # [V]

    def __post_init__(self) -> None:
        if not isinstance(self.series_resistance, tuple) or len(self.series_resistance) != 2:
            raise SceneError(f"series_resistance: expected 2 values, got {self.series_resistance!r}")
        for j, r in enumerate(self.series_resistance):
            check_range(f"series_resistance[{j}]", r, 0.0, 1e9, lo_open=True)
        if self.leakage_resistance is not None:
            check_range("leakage_resistance", self.leakage_resistance, 0.0, 1e15, lo_open=True)
        if not isinstance(self.cap_deviation, tuple) or len(self.cap_deviation) != 3:
            raise SceneError(f"cap_deviation: expected 3 coefficients, got {self.cap_deviation!r}")
        for n, c in enumerate(self.cap_deviation):
            check_range(f"cap_deviation[{n}]", c, -0.5, 0.5)
        check_range("cap_deviation_vref", self.cap_deviation_vref, 0.0, 1e5, lo_open=True)


@dataclass(frozen=True)
class AdcConfig:
    """Voltage and current acquisition (sec. 4.3.1: 10 kHz)."""

    sample_rate: float = ADC_RATE  # [Hz]
    voltage_range: float = 3300.0  # [V] full scale +-
    voltage_bits: int = 16
    voltage_noise: float = 0.5  # [V] RMS
    current_range: float = 5e-3  # [A] full scale +-
    current_bits: int = 16
    current_noise: float = 1e-6  # [A] RMS

    def __post_init__(self) -> None:
        if self.sample_rate != ADC_RATE:
            raise SceneError(f"sample_rate: must be {ADC_RATE:g} Hz (the thesis' rig; the estimators and bag "
                             f"layout assume it), got {self.sample_rate!r}")  # fmt: skip
        check_range("voltage_range", self.voltage_range, 0.0, 1e5, lo_open=True)
        check_range("current_range", self.current_range, 0.0, 10.0, lo_open=True)
        check_range("voltage_noise", self.voltage_noise, 0.0, 1e3)
        check_range("current_noise", self.current_noise, 0.0, 1.0)
        for name in ("voltage_bits", "current_bits"):
            b = getattr(self, name)
            if isinstance(b, bool) or not isinstance(b, int) or not 2 <= b <= 32:
                raise SceneError(f"{name}: expected an integer 2 .. 32, got {b!r}")


@dataclass(frozen=True)
class CameraConfig:
    """Optical tracking stub (sec. 4.3.2): 120 fps, about 0.2 mm per pixel."""

    rate: float = 120.0  # [Hz]
    mm_per_px: float = 0.2  # [mm/px] image scale
    noise_px: float = 0.1  # [px] RMS tracking noise of each dot coordinate
    dot_baseline: float = 19.3e-3  # [m] distance of the two top-plate dots that give alpha
    latency: float = 0.008  # [s] capture-to-publish delay
    drop_probability: float = 0.01  # probability that a frame is lost

    def __post_init__(self) -> None:
        check_range("rate", self.rate, 0.0, 1000.0, lo_open=True)
        check_range("mm_per_px", self.mm_per_px, 0.0, 100.0, lo_open=True)
        check_range("noise_px", self.noise_px, 0.0, 100.0)
        check_range("dot_baseline", self.dot_baseline, 0.0, 1.0, lo_open=True)
        check_range("latency", self.latency, 0.0, 1.0)
        check_range("drop_probability", self.drop_probability, 0.0, 0.99)

    @property
    def position_sigma(self) -> float:
        return self.noise_px * self.mm_per_px * 1e-3


@dataclass(frozen=True)
class MismatchConfig:
    """Spread of the true plant around the nominal parameters (uniform draws)."""

    yeoh_rel: float = 0.05  # relative, each Yeoh coefficient of each DEA
    offset: float = 0.2e-3  # [m] each mounting offset a_j, b_j, v_j, w_j
    damping_rel: float = 0.10  # relative, d_x, d_y, d_alpha, eta_j

    def __post_init__(self) -> None:
        check_range("yeoh_rel", self.yeoh_rel, 0.0, 0.5)
        check_range("offset", self.offset, 0.0, 2e-3)
        check_range("damping_rel", self.damping_rel, 0.0, 0.9)


FIDELITY_LEVELS = ("ideal", "realistic")
#: the plant's backbone models (``FidelityConfig.backbone``)
BACKBONES = ("bcm", "elastica")
#: EI of the elastica plant's strip over Table B.2's (a BCM-identified value, sec. 4.3.3): the factor that puts the
#: nominal Gen. B's 0-V wells and switching voltages on the elastica closest to the BCM's, with l_cr refitted too
#: (tplat_sim.elastica_plant.fit_backbone; docs/design-notes.md sec. 12)
ELASTICA_EI_SCALE = 2.123


@dataclass(frozen=True)
class FidelityConfig:
    """How far the simulated rig departs from the estimators' model (scene key ``fidelity``, ``--fidelity``).

    ``ideal`` (every effect off) is the estimators' own full model (4.19) on a plant drawn with
    :class:`MismatchConfig`. ``realistic`` switches on the effects that the thesis measured on
    its hardware, each with its own switch; the defaults and their sources are in
    docs/design-notes.md sec. 12. A scene may give ``fidelity: realistic`` or a mapping such as
    ``{level: realistic, hysteresis: false}``: the level's defaults, then the overrides.
    """

    level: str = "ideal"
    hysteresis: bool = False  # Maxwell-Lion branches (3.68)-(3.72), Table 3.6, on each DEA's force
    hysteresis_scale: float = 1.0  # scales the branches' stiffnesses (1 = Table 3.6 carried over)
    parasitic_fraction: float = 0.0  # parasitic capacitance in parallel with each DEA, in units of its C_0
    parasitic_drift: float = 0.0  # rise of the parasitic capacitance [units of C_0] over drift_time_s
    drift_time_s: float = 600.0  # [s] (a warming cable and connector: first-order, time constant drift_time_s)
    resistance_stretch_exponent: float = 0.0  # R_s = R_s0 (lambda / lambda_0)^n: stretched electrode
    cap_direction: float = 0.0  # C (1 + c tanh(l_dot / 1 mm/s) (v / 3 kV)^2): direction-dependent voltage effect
    wide_draw: bool = False  # manufacturing tolerances of the parameters the calibration does not identify
    assembly: bool = False  # adjust l_cr until the robot passes acceptance (else reject and redraw)
    backbone: str = "bcm"  # the plant's steel strip: "bcm" (4.12, the estimators' model) or "elastica"
    elastica_ei_scale: float = ELASTICA_EI_SCALE  # EI of the elastica strip in units of the parameter set's E I

    def __post_init__(self) -> None:
        if self.level not in FIDELITY_LEVELS:
            raise SceneError(f"level: {self.level!r} is not one of {', '.join(FIDELITY_LEVELS)}")
        if self.backbone not in BACKBONES:
            raise SceneError(f"backbone: {self.backbone!r} is not one of {', '.join(BACKBONES)}")
        check_range("elastica_ei_scale", self.elastica_ei_scale, 0.2, 10.0)
        for name in ("hysteresis", "wide_draw", "assembly"):
            if not isinstance(getattr(self, name), bool):
                raise SceneError(f"{name}: expected true or false, got {getattr(self, name)!r}")
        check_range("hysteresis_scale", self.hysteresis_scale, 0.0, 5.0)
        check_range("parasitic_fraction", self.parasitic_fraction, 0.0, 0.5)
        check_range("parasitic_drift", self.parasitic_drift, -0.1, 0.1)
        check_range("drift_time_s", self.drift_time_s, 0.0, 1e6, lo_open=True)
        check_range("resistance_stretch_exponent", self.resistance_stretch_exponent, 0.0, 4.0)
        check_range("cap_direction", self.cap_direction, -0.1, 0.1)

    @property
    def is_ideal(self) -> bool:
        """Every effect off: the plant is the estimators' model (the level name alone does not decide)."""
        return FidelityConfig(**{**self.__dict__, "level": "ideal"}) == FidelityConfig()


#: the realistic level's defaults (sources: docs/design-notes.md sec. 12)
REALISTIC = {"hysteresis": True, "hysteresis_scale": 1.0, "parasitic_fraction": 0.03, "parasitic_drift": 0.005,
             "drift_time_s": 600.0, "resistance_stretch_exponent": 2.0, "cap_direction": 0.005, "wide_draw": True,
             "assembly": True, "backbone": "elastica"}  # fmt: skip


#: the level of a scene without a ``fidelity`` key (``tplat sim``, ``tplat run``, ``make demo``, bags/)
DEFAULT_FIDELITY = "realistic"


def fidelity_from(spec: Any, where: str = "fidelity") -> FidelityConfig:
    """A :class:`FidelityConfig` from a scene's ``fidelity`` entry: a level name or a mapping with ``level``.

    No entry is :data:`DEFAULT_FIDELITY`; a mapping without ``level`` overrides that level's defaults.
    """
    if spec is None or spec == {}:
        spec = {"level": DEFAULT_FIDELITY}
    if isinstance(spec, str):
        spec = {"level": spec}
    if not isinstance(spec, dict):
        raise SceneError(f"{where}: expected 'ideal', 'realistic' or a mapping, got {spec!r}")
    level = spec.get("level", DEFAULT_FIDELITY)
    if level not in FIDELITY_LEVELS:
        raise SceneError(f"{where}.level: {level!r} is not one of {', '.join(FIDELITY_LEVELS)}")
    base = dict(REALISTIC) if level == "realistic" else {}
    overrides = {k: v for k, v in spec.items() if k != "level"}
    return from_dict(FidelityConfig, {**base, **overrides, "level": level}, where)
