#!/usr/bin/env bash
# Regenerate the reference bags in bags/: the five scenes of thesis Table 5.1 on the
# reference robot (plant seed 1), noise seed 0, on the default (realistic) rig.
# Deterministic: the same command rewrites identical bags (tests/test_reference_bags.py
# checks one of them). With --calibrate it also refits the two committed reference
# calibrations: the realistic one on bags/sine, the ideal one on the ideal rig's sine
# (made in out/ideal/, git-ignored; the tests make their ideal bags the same way).
set -euo pipefail
cd "$(dirname "$0")/.."
# numpy picks its ufuncs' SIMD code by CPU, and its AVX-512 tanh/exp differ from the AVX2 ones in the last bit
# (the ground truth's capacitance, 18 of bags/sine's 52130 messages, 1 ulp): the bags are made on the AVX2
# paths, which every x86-64-v3 host has, so that they regenerate identically there and on AVX-512 hosts
export NPY_DISABLE_CPU_FEATURES="${NPY_DISABLE_CPU_FEATURES-X86_V4 AVX512_ICL AVX512_SPR}"
for scene in sine modulated_sine steps stairs manual_pushing; do
  .venv/bin/tplat sim "$scene" --out "bags/$scene" --seed 0 --plant-seed 1 --force --fidelity realistic
done
du -sh bags/*/ | sort -k2
if [[ "${1:-}" == "--calibrate" ]]; then
  data=src/tplat_sensing/tplat_sensing/data
  .venv/bin/tplat calibrate all bags/sine -o "$data/calibration_reference.yaml" --force
  .venv/bin/tplat sim sine --out out/ideal/sine --seed 0 --plant-seed 1 --fidelity ideal --force
  .venv/bin/tplat calibrate all out/ideal/sine -o "$data/calibration_ideal.yaml" --force
fi
