"""``tplat sim``: a scene simulated offline into a rosbag2 MCAP bag (``sim tensile``: the tensile-test rig)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from tplat_sensing.cli.common import (
    BLOCK_SIZE,
    DURATION,
    SEED,
    _dumps,
    _namespace,
    _number,
)
from tplat_sensing.params import ParameterError
from tplat_sim.cli.common import (
    _add_backbone_arg,
    _add_fidelity_args,
    _scene_names,
    _scene_with_overrides,
)


def cmd_sim(args: argparse.Namespace) -> int:
    from tplat_sim.offline import simulate_to_bag

    if args.scene == "tensile" and not Path(args.scene).exists():
        return cmd_sim_tensile(args)
    if args.load_cell_noise is not None:
        raise ParameterError("--load-cell-noise is for 'tplat sim tensile' only")
    scene = _scene_with_overrides(args)
    summary = simulate_to_bag(scene, args.out, seed=args.seed, plant_seed=args.plant_seed, ns=args.ns,
                              block_size=args.block_size, overwrite=args.force, progress=not args.json,
                              raw_draw=args.raw_draw)  # fmt: skip
    if args.json:
        print(_dumps(summary))
        return 0
    print(f"wrote {summary['bag']}: scene {scene.name} ({scene.fidelity.level} rig), {scene.duration:.1f} s simulated in {summary['wall_s']:.2f} s "
          f"({1 / summary['real_time_factor']:.0f}x faster than real time), seed {args.seed}, plant seed {args.plant_seed}")  # fmt: skip
    for topic, n in sorted(summary["messages"].items()):
        print(f"  {topic:34s} {n:7d} messages")
    return 0


def cmd_sim_tensile(args: argparse.Namespace) -> int:
    """``tplat sim tensile``: the tensile campaign of sec. 3.2.2 (Table 3.5 specimen, Table 3.6 Maxwell-Lion)."""
    from tplat_sensing.models.rdea import MaxwellLion
    from tplat_sim.tensile import TensileCampaign, simulate_campaign, write_campaign

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ParameterError(f"{out}: is not a directory")
    if (out / "tensile.csv").exists() and not args.force:
        raise ParameterError(f"{out / 'tensile.csv'} exists; --force replaces it")
    campaign = (
        TensileCampaign() if args.load_cell_noise is None else TensileCampaign(force_noise_n=args.load_cell_noise)
    )
    model = MaxwellLion()
    t0 = time.perf_counter()
    summary = write_campaign(out, simulate_campaign(model, campaign, seed=args.seed), model=model,
                             campaign=campaign, seed=args.seed)  # fmt: skip
    summary["wall_s"] = time.perf_counter() - t0
    if args.json:
        print(_dumps(summary))
    else:
        print(f"wrote {out}/tensile.csv and specimen.yaml: {len(summary['experiments'])} tests "
              f"({', '.join(summary['experiments'])}), {summary['samples']} samples at 1 kHz")  # fmt: skip
    return 0


def register(sub: Any, groups: dict[str, Any]) -> None:
    """Add this group's verbs to ``sub`` (``groups``: other packages' verb groups, e.g. ``bag``)."""
    sim = sub.add_parser("sim", help="simulate a scene offline (faster than real time) into a rosbag2 MCAP bag")
    sim.add_argument(
        "scene",
        help=f"built-in scene ({', '.join(_scene_names())}), a scene YAML file, or 'tensile' "
        "(the tensile campaign of sec. 3.2.2 as CSV)",
    )
    sim.add_argument("--out", required=True, help="bag directory to write")
    sim.add_argument("--seed", type=SEED, default=0, help="noise seed of this run (default 0)")
    sim.add_argument("--plant-seed", type=SEED, default=1, help="seed of the plant draw; 1 = the reference robot")
    sim.add_argument("--duration", type=DURATION, help="override the scene duration [s]")
    sim.add_argument("--ns", type=_namespace, default="tplat", help="namespace of the topics (default tplat)")
    sim.add_argument(
        "--block-size", type=BLOCK_SIZE, default=20, help="samples per amplifier block (default 20 = 2 ms)"
    )
    sim.add_argument("--force", action="store_true", help="overwrite an existing bag directory")
    sim.add_argument("--json", action="store_true", help="print a JSON summary")
    _add_fidelity_args(sim)
    _add_backbone_arg(sim)
    sim.add_argument("--load-cell-noise", type=_number(0.0, 1.0, unit=" N"), metavar="N",
                     help="tensile only: RMS force noise of the load cell [N] (default 0.005)")  # fmt: skip
    sim.set_defaults(func=cmd_sim)
