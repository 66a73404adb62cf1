"""``tplat analyze population``: the realistic rig's robots as drawn and as built (assembly, acceptance).

For plant seeds 1..N: the raw draw (the MismatchConfig draw plus the manufacturing tolerances of
:mod:`tplat_sim.robot_build`) through the acceptance test, then the assembly step (l_cr
adjustment, redraws of rejected robots). Reports the raw and the accepted population: the
acceptance rate, the 0-V wells, the switching voltages, the adjustments and redraws.
"""

from __future__ import annotations

import math
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from tplat_sensing.params import load_params
from tplat_sim.plant import draw_plant
from tplat_sim.rig_config import MismatchConfig, fidelity_from


def _one(seed: int) -> dict[str, Any]:
    fid = fidelity_from("realistic")
    nominal = load_params("genb")
    _p, raw = draw_plant(nominal, MismatchConfig(), seed, fid, raw_draw=True)
    _p, built = draw_plant(nominal, MismatchConfig(), seed, fid)
    return {"plant_seed": seed, "raw": raw["acceptance"], "built": built["acceptance"], "attempt": built["attempt"],
            "adjustment_mm": {k: v * 1e3 for k, v in built["adjustment_m"].items()}}  # fmt: skip


def _stats(values: list[float]) -> dict[str, float] | None:
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], float)
    if not len(v):
        return None
    return {"n": int(len(v)), "min": float(v.min()), "p50": float(np.median(v)), "max": float(v.max()),
            "mean": float(v.mean())}  # fmt: skip


def _summary(accs: list[dict[str, Any]]) -> dict[str, Any]:
    bist = [a for a in accs if a["bistable"]]
    wells_pos = [a["wells_deg"][-1] for a in accs if a["wells_deg"] and a["wells_deg"][-1] > 0]
    wells_neg = [a["wells_deg"][0] for a in accs if a["wells_deg"] and a["wells_deg"][0] < 0]
    mono = [a["wells_deg"][0] for a in accs if len(a["wells_deg"]) == 1]
    sweep = [a.get("sweep") for a in accs if a.get("sweep")]
    return {
        "robots": len(accs), "accepted": sum(a["accepted"] for a in accs),
        "acceptance_rate": sum(a["accepted"] for a in accs) / max(1, len(accs)),
        "bistable_at_0v": len(bist), "monostable_at_0v": len(mono), "monostable_well_deg": _stats(mono),
        "positive_well_deg": _stats(wells_pos), "negative_well_deg": _stats(wells_neg),
        "elastic_switch_from_positive_v": _stats([a["switch_from_positive_v"] for a in accs]),
        "elastic_switch_from_negative_v": _stats([a["switch_from_negative_v"] for a in accs]),
        "actuated_switch_v": _stats([v for s in sweep for v in s["switch_v"]]),
    }  # fmt: skip


def population(robots: int = 24, *, workers: int = 2) -> dict[str, Any]:
    """Raw and built populations of plant seeds 1..robots (in parallel processes)."""
    seeds = list(range(1, robots + 1))
    if workers > 1:
        with ProcessPoolExecutor(workers) as ex:
            rows = list(ex.map(_one, seeds))
    else:
        rows = [_one(s) for s in seeds]
    adj = [r["adjustment_mm"] for r in rows]
    return {
        "fidelity": "realistic", "robots": robots, "per_robot": rows,
        "raw": _summary([r["raw"] for r in rows]),
        "built": {**_summary([r["built"] for r in rows]),
                  "redrawn": sum(r["attempt"] > 0 for r in rows),
                  "adjusted": sum(any(v != 0.0 for v in a.values()) for a in adj),
                  "adjustment_l_cr1_mm": _stats([a["l_cr1"] for a in adj]),
                  "adjustment_l_cr2_mm": _stats([a["l_cr2"] for a in adj]),
                  "adjustment_abs_max_mm": _stats([max(abs(a["l_cr1"]), abs(a["l_cr2"])) for a in adj])},
    }  # fmt: skip


def format_report(res: dict[str, Any]) -> str:
    def st(d: dict[str, float] | None, unit: str = "") -> str:
        return "-" if d is None else f"{d['min']:.1f} / {d['p50']:.1f} / {d['max']:.1f}{unit} (n={d['n']})"

    raw, built = res["raw"], res["built"]
    lines = [f"realistic rig, plant seeds 1..{res['robots']} (min / median / max)", "",
             f"{'':34s} {'raw draw':>34s} {'as built':>34s}"]  # fmt: skip
    rows = [("accepted", f"{raw['accepted']}/{raw['robots']} ({100 * raw['acceptance_rate']:.0f} %)",
             f"{built['accepted']}/{built['robots']} ({100 * built['acceptance_rate']:.0f} %)"),
            ("bistable at 0 V", str(raw["bistable_at_0v"]), str(built["bistable_at_0v"])),
            ("monostable at 0 V: the well [deg]", st(raw["monostable_well_deg"]), st(built["monostable_well_deg"])),
            ("positive 0-V well [deg]", st(raw["positive_well_deg"]), st(built["positive_well_deg"])),
            ("negative 0-V well [deg]", st(raw["negative_well_deg"]), st(built["negative_well_deg"])),
            ("elastic switch from + well [V]", st(raw["elastic_switch_from_positive_v"]),
             st(built["elastic_switch_from_positive_v"])),
            ("elastic switch from - well [V]", st(raw["elastic_switch_from_negative_v"]),
             st(built["elastic_switch_from_negative_v"])),
            ("actuated switch, |dv| [V]", st(raw["actuated_switch_v"]), st(built["actuated_switch_v"]))]  # fmt: skip
    lines += [f"{a:34s} {b:>34s} {c:>34s}" for a, b, c in rows]
    lines += ["", f"assembly: {built['adjusted']} adjusted, {built['redrawn']} redrawn; |adjustment| of l_cr "
              f"{st(built['adjustment_abs_max_mm'], ' mm')}; l_cr1 {st(built['adjustment_l_cr1_mm'], ' mm')}, "
              f"l_cr2 {st(built['adjustment_l_cr2_mm'], ' mm')}"]  # fmt: skip
    return "\n".join(lines)
