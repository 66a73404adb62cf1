#!/usr/bin/env bash
# Regenerate the reference bags in bags/: the five scenes of thesis Table 5.1 on the
# reference robot (plant seed 1), noise seed 0. Deterministic: the same command
# rewrites identical bags (tests/test_reference_bags.py checks one of them).
set -euo pipefail
cd "$(dirname "$0")/.."
for scene in sine modulated_sine steps stairs manual_pushing; do
  .venv/bin/tplat sim "$scene" --out "bags/$scene" --seed 0 --plant-seed 1 --force
done
du -sh bags/*/ | sort -k2
