"""What the verbs of tplat_sim share: parameter-set, scene, fidelity and network options."""

from __future__ import annotations

import argparse
from typing import Any

from tplat_sensing.params import ParameterError, TPlatformParams, load_params


def _params_from_args(args: argparse.Namespace) -> TPlatformParams:
    params = load_params(args.params)
    if args.set:
        overrides = {}
        for item in args.set:
            if "=" not in item:
                raise ParameterError(f"--set {item!r}: expected NAME=VALUE (e.g. l_cr1=3.425mm)")
            k, v = item.split("=", 1)
            overrides[k.strip()] = v.strip()
        params = params.with_overrides(overrides)
        params = params.replace(name=f"{params.name}+{','.join(args.set)}")
    if getattr(args, "symmetric", None):
        params = params.symmetric(0 if args.symmetric == "left" else 1)
    return params


def _add_param_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--params", default="genb", help="parameter set: gena, genb (default) or a YAML file")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="override a parameter; SI, or with a unit: l_cr1=3.425mm, C_1h=380,84,-51.7kPa, L_1[0]=0.026")  # fmt: skip
    p.add_argument("--symmetric", choices=("left", "right"),
                   help="set both DEA sides to the left or right values (sec. 4.2.1 assumes symmetry)")  # fmt: skip


def _scene_with_overrides(args: argparse.Namespace) -> Any:
    """The scene of ``args.scene`` with --duration and --fidelity applied."""
    from tplat_sim.scene import load_scene

    scene = load_scene(args.scene)
    if args.duration is not None:
        scene = scene.with_duration(args.duration)
    if getattr(args, "fidelity", None):
        scene = scene.with_fidelity(args.fidelity)
    if getattr(args, "backbone", None):
        spec = scene.raw.get("fidelity") or {}
        spec = dict(spec) if isinstance(spec, dict) else {"level": spec}
        scene = scene.with_fidelity({**spec, "level": scene.fidelity.level, "backbone": args.backbone})
    return scene


def _add_fidelity_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--fidelity", choices=("ideal", "realistic"),
                   help="the rig: 'ideal' (the estimators' own model) or 'realistic' (hysteresis, parasitics, "
                        "tolerances, assembly; docs/design-notes.md sec. 12); default: the scene's (realistic unless it "
                        "says)")  # fmt: skip
    p.add_argument("--raw-draw", action="store_true",
                   help="realistic rig: skip the assembly step (the raw population, which may not switch)")  # fmt: skip


def _fidelity_spec(args: argparse.Namespace, default: str | None = None) -> Any:
    """--fidelity (or ``default``) with --backbone: a level name, a ``fidelity`` mapping, or None."""
    level = args.fidelity or default
    if not getattr(args, "backbone", None):
        return level
    return {"level": level or "realistic", "backbone": args.backbone}


def _checked_augment(args: argparse.Namespace, *, calibrated: bool = False) -> tuple[str, ...] | None:
    """--augment as EKF2's optional states; a clear error (exit 2) before anything starts.

    Not given: () (plain EKF2), or with ``calibrated`` None (the calibration's ``noise.ekf2_states``);
    ``none``: plain EKF2."""
    if args.augment is None:
        return None if calibrated else ()
    from tplat_sensing.estimators.pose import EkfConfig
    from tplat_sensing.params import ParameterError

    try:
        return EkfConfig(estimator=getattr(args, "estimator", "ekf2"), augment=args.augment).augment
    except ValueError as exc:
        raise ParameterError(f"--augment: {exc}") from None


def _add_backbone_arg(p: argparse.ArgumentParser) -> None:
    from tplat_sim.rig_config import BACKBONES

    p.add_argument("--backbone", choices=BACKBONES,
                   help="the plant's steel strip: bcm (4.12, the estimators' model) or elastica (an independent "
                        "large-deflection rod, docs/design-notes.md sec. 12); default: the scene's (realistic: elastica)")  # fmt: skip


def _scene_names() -> tuple[str, ...]:
    from tplat_sim.scene import builtin_scenes

    return builtin_scenes()
