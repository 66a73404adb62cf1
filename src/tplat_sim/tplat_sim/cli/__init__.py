"""tplat_sim's verbs of the ``tplat`` command: the simulator, the live rig and the analyses.

The command itself is :mod:`tplat_sensing.cli`; this package adds its verbs through the entry
point ``sim = tplat_sim.cli:register`` (group ``tplat.commands``), and ``python -m tplat_sim.cli``
runs the whole command with them. The verbs of tplat_sensing (``replay``, ``calibrate``,
``tune``, ``bag info|import|export|view``) are in :mod:`tplat_sensing.cli`. One module per verb
group, each with its parser (``register``); shared options in :mod:`tplat_sim.cli.common` and
:mod:`tplat_sensing.cli.common`. Here:

* ``tplat analyze bistability``: equilibria, stability and switching voltages of the
  T-Platform (thesis sec. 4.2), with the plots of Fig. 4.2-4.4 and 4.6.
* ``tplat analyze dynamics``: well-switching time under a voltage step and the
  stiffness ratio (5.11) of the full and reduced models.
* ``tplat analyze rdea``: 3R / 1R / SU model comparison of Fig. 3.5-3.7.
* ``tplat analyze overview``: all of the above for Gen. B with plots.
* ``tplat sim``: a scene simulated offline into a rosbag2 MCAP bag.
* ``tplat run``: a scene live (hardware, camera, recorder as separate ROS 2 processes).
* ``tplat record``: live topics into a bag.
* ``tplat soak``: the live chain for minutes against its targets.
* ``tplat control sim|study``, ``tplat study robots``, ``tplat stress``, ``tplat identify``.
* ``tplat bench estimators``: run time against error per estimator, integrator and rate (Fig. 5.10).
* ``tplat bag plot``: voltages, currents, DEA lengths and pose of a bag as a PNG.
* ``tplat demo``: the main job (``make demo``): the default scene live, then its
  bag summary and plot.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from tplat_sensing.cli import main as _tplat_main
from tplat_sim.cli import analyze, bag, bench, control, identify, live, sim, stress, study

__all__ = ["register", "build_parser", "main"]

#: the verb groups, in the order of ``tplat --help``
GROUPS = (analyze, sim, identify, live, bag, stress, control, study, bench)


def register(sub: Any, groups: dict[str, Any]) -> None:
    """tplat_sim's verbs (the entry point ``sim`` of the group ``tplat.commands``): analyze, sim, run, soak,
    record, demo, control, study, stress, bench, identify, and ``bag plot`` in the bag group of tplat_sensing."""
    for group in GROUPS:
        group.register(sub, groups)


def build_parser() -> argparse.ArgumentParser:
    """The whole ``tplat`` parser (tplat_sensing's verbs and these), as :func:`tplat_sensing.cli.build_parser`."""
    from tplat_sensing.cli import build_parser as _build

    return _build(extra=(register,))


def main(argv: list[str] | None = None) -> int:
    """``python -m tplat_sim.cli``: the ``tplat`` command with this package's verbs, installed entry points or not."""
    return _tplat_main(argv, extra=(register,))


if __name__ == "__main__":
    sys.exit(main())
