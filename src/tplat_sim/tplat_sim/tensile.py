"""``tplat sim tensile``: the tensile campaign of thesis sec. 3.2.2 on one simulated RDEA specimen.

The specimen is Table 3.5's (L_1 = 68 mm, R_o = 1.54 mm, R_i = 0, L_3 = 48 um), its material
the Maxwell-Lion model (3.68)-(3.72) with the "Maxwell-Lion" column of Table 3.6
(:class:`tplat_sensing.models.rdea.MaxwellLion`). A linear motor imposes a sinusoidal
displacement of increasing amplitude (Fig. 3.19) at 0.1 Hz and 2.5 Hz, each at 0, 2.5 and
3 kV. The load cell's force is recorded at 1 kHz (as in the thesis) with white noise; the
model runs at 10 kHz and is sampled down, so that a fit at the recording rate is not the
generating computation.

Format (also what ``tplat identify hysteresis`` reads from a user's own tests):

* ``tensile.csv``: one row per sample, header
  ``experiment,frequency_hz,calibration,t_s,l1_m,force_n,voltage_v``. ``experiment`` names
  a test (rows of one test are consecutive, t_s increasing), ``frequency_hz`` its loading
  frequency, ``calibration`` 1 for the calibration half and 0 for validation (sec. 3.2.2),
  ``l1_m`` the specimen length, ``force_n`` the measured force, ``voltage_v`` the applied
  voltage.
* ``specimen.yaml``: the geometry and fixed parameters of Table 3.5 (``L_1, L_3, R_o, R_i,
  alpha_e, eta_b, eps_r, eps_0`` in SI). Optional for a user's data (Table 3.5 is the
  default). For simulated data it also holds the true material parameters and the noise.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from tplat_sensing.models.rdea import MaxwellLion

#: Table 3.5: the specimen of the frequency campaign (SI)
SPECIMEN = {"L_1": 68e-3, "L_3": 48e-6, "R_o": 1.54e-3, "R_i": 0.0, "alpha_e": 0.74, "eta_b": 0.72, "eps_r": 2.8,
            "eps_0": 8.85e-12}  # fmt: skip


@dataclass(frozen=True)
class TensileCampaign:
    """The campaign of sec. 3.2.2; the stretch profile is our reading of Fig. 3.19 (documented in the design notes)."""

    frequencies_hz: tuple[float, ...] = (0.1, 2.5)
    voltages_v: tuple[float, ...] = (0.0, 2500.0, 3000.0)
    cycles: int = 5  # amplitude grows linearly, one step per cycle: earlier loops are inner loops of later ones
    max_stretch: float = 1.5
    record_rate_hz: float = 1000.0  # "The raw force-displacement data was recorded at a sample rate of 1 kHz"
    sim_rate_hz: float = 10000.0
    force_noise_n: float = 5e-3  # [N] RMS, white: about 0.05 % of the 10 N load cell (ME KD40s 10 N)
    #: the calibration half: (frequency, voltage) pairs; the other three are validation
    calibration: tuple[tuple[float, float], ...] = ((0.1, 0.0), (0.1, 3000.0), (2.5, 2500.0))


def stretch_profile(t: np.ndarray, frequency: float, cycles: int, max_stretch: float) -> np.ndarray:
    """lambda_1(t): 1 + A_c (1 - cos 2 pi f t) / 2 with A_c = (c + 1) / cycles (max_stretch - 1) in cycle c."""
    c = np.minimum(np.floor(t * frequency), cycles - 1)
    amp = (c + 1) / cycles * (max_stretch - 1.0)
    return 1.0 + amp * (1.0 - np.cos(2 * math.pi * frequency * t)) / 2.0


def simulate_campaign(model: MaxwellLion | None = None, campaign: TensileCampaign | None = None, *, seed: int = 0,
                      specimen: dict[str, float] | None = None) -> list[dict[str, Any]]:  # fmt: skip
    """The campaign's experiments: dicts with name, frequency, calibration flag and t, l1, force, voltage arrays."""
    model = model or MaxwellLion()
    campaign = campaign or TensileCampaign()
    spec = {**SPECIMEN, **(specimen or {})}
    area = math.pi * (spec["R_o"] ** 2 - spec["R_i"] ** 2)
    rng = np.random.default_rng([seed, 37])
    out = []
    sub = int(round(campaign.sim_rate_hz / campaign.record_rate_hz))
    for f in campaign.frequencies_hz:
        for v in campaign.voltages_v:
            duration = campaign.cycles / f
            t = np.arange(int(round(duration * campaign.sim_rate_hz)) + 1) / campaign.sim_rate_hz
            lam = stretch_profile(t, f, campaign.cycles, campaign.max_stretch)
            sigma = model.simulate(t, lam, voltage=v)["sigma"]
            t, lam, sigma = t[::sub], lam[::sub], sigma[::sub]
            force = sigma * area / lam + campaign.force_noise_n * rng.standard_normal(len(t))  # (3.73) inverted
            out.append({"experiment": f"{f:g}Hz_{v / 1e3:g}kV", "frequency_hz": f,
                        "calibration": (f, v) in campaign.calibration, "t": t, "l1": lam * spec["L_1"],
                        "force": force, "voltage": np.full(len(t), v)})  # fmt: skip
    return out


def write_campaign(out: str | Path, experiments: list[dict[str, Any]], *, model: MaxwellLion | None = None,
                   campaign: TensileCampaign | None = None, seed: int = 0) -> dict[str, Any]:  # fmt: skip
    """Write ``tensile.csv`` and ``specimen.yaml`` into ``out`` (each by a temporary file and a rename)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = ["experiment,frequency_hz,calibration,t_s,l1_m,force_n,voltage_v"]
    for e in experiments:
        cal = int(e["calibration"])
        for k in range(len(e["t"])):
            rows.append(f"{e['experiment']},{e['frequency_hz']:g},{cal},{e['t'][k]:.6f},{e['l1'][k]:.9e},"
                        f"{e['force'][k]:.9e},{e['voltage'][k]:.6g}")  # fmt: skip
    tmp = out / ".tensile.csv.partial"
    tmp.write_text("\n".join(rows) + "\n")
    tmp.replace(out / "tensile.csv")
    meta: dict[str, Any] = {"specimen": dict(SPECIMEN), "source": "tplat sim tensile", "seed": seed}
    if model is not None:
        meta["true_model"] = {"yeoh": list(model.yeoh), "k_p": list(model.k_p), "eta_p": list(model.eta_p),
                              "k_v": list(model.k_v), "eta_v": list(model.eta_v), "eta_v0": model.eta_v0}  # fmt: skip
    if campaign is not None:
        meta["campaign"] = {k: (list(map(list, v)) if k == "calibration" else list(v) if isinstance(v, tuple) else v)
                            for k, v in asdict(campaign).items()}  # fmt: skip
    tmp = out / ".specimen.yaml.partial"
    tmp.write_text(yaml.safe_dump(meta, sort_keys=False))
    tmp.replace(out / "specimen.yaml")
    return {"dir": str(out), "experiments": [e["experiment"] for e in experiments],
            "samples": int(sum(len(e["t"]) for e in experiments))}  # fmt: skip
