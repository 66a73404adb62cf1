"""How well the two DEA lengths fix the pose at a robot's wells (the pushing floor, design notes sec. 14).

usage: python scripts/length_observability.py [--calib FILE] [--dv-kv 0 3 -3]

For each stable equilibrium of the reduced landscape (4.28) at each Delta v, the SVD of the lengths'
Jacobian d zeta / d r (4.26) (``models.tplatform.length_observability``): its singular values, the
pose direction the lengths see least, and the sigma of q_x and alpha that one sample of both lengths
leaves, each with 35 um of noise (sec. 5.1.1's RLS on the rig). A push moves the platform along that
direction, which only the model's equilibrium pins down. ``--calib``: a robot's calibration (kinematics and dynamics
applied to Table B.2), default the nominal robot.
"""

from __future__ import annotations

import argparse
import math

from tplat_sensing.calibration import Calibration, CalibrationError
from tplat_sensing.models.equilibria import reduced_critical_points
from tplat_sensing.models.tplatform import length_observability
from tplat_sensing.params import load_params


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calib", help="a calibration file (default: the nominal Table B.2 robot)")
    ap.add_argument("--dv-kv", type=float, nargs="+", default=[0.0, 3.0, -3.0], help="Delta v values [kV]")
    ap.add_argument("--length-sigma-um", type=float, default=35.0, help="one sample's length noise [um]")
    args = ap.parse_args()
    if not (math.isfinite(args.length_sigma_um) and args.length_sigma_um > 0):
        ap.error(f"--length-sigma-um: a positive number, got {args.length_sigma_um}")
    params = load_params("genb")
    if args.calib:
        try:
            params = Calibration.load(args.calib).apply_to(params)
        except CalibrationError as exc:
            ap.exit(1, f"length_observability: {exc}\n")
    print(
        "dv kV | well q_x mm, alpha deg | singular values [m/m, m/rad] | condition | weak direction "
        f"(q_x mm per alpha deg) | sigma of q_x mm, alpha deg from {args.length_sigma_um:g} um on each length"
    )
    for dv in args.dv_kv:
        for eq in reduced_critical_points(params, dv * 1e3):
            if not eq.stable:
                continue
            r = (eq.q[0], eq.q[2])
            o = length_observability(r, params, args.length_sigma_um * 1e-6)
            s, w, sig = o["singular_values"], o["weak_direction"], o["pose_sigma"]
            print(
                f"{dv:+.1f} | {r[0] * 1e3:+.2f}, {math.degrees(r[1]):+.2f} | {s[0]:.4f}, {s[1]:.2e} | "
                f"{o['condition']:.0f} | {w[0] * 1e3 / math.degrees(w[1]):+.3f} | "
                f"{sig[0] * 1e3:.2f}, {math.degrees(sig[1]):.2f}"
            )


if __name__ == "__main__":
    main()
