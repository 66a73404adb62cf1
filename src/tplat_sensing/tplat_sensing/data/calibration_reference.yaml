# tplat calibration (written by: tplat calibrate lengths bags/sine -o src/tplat_sensing/tplat_sensing/data/calibration_reference.yaml)
# length_map: thesis eq. (5.10) per DEA in scaled form, fitted by least squares against
# camera pivot distances - 2 l_cr (nominal), with the RLS capacitance and actuation voltage.
kind: tplat_calibration
version: 1
params: genb
length_map:
  equation: l_j = sum_{m=0..1, n=0..3} p[j][m][n] (C_j / c_ref_j)^m (v_j / v_ref)^n  (thesis
    eq. 5.10, scaled)
  units:
    p: m
    c_ref: F
    v_ref: V
  v_ref: 3000.0
  dea1:
    c_ref: 1.1491090389933727e-09
    p:
    - - -3.5624800221198674e-06
      - -5.607753696988682e-05
      - 0.0014090010964069959
      - -0.0017269508493182781
    - - 0.025608985630315557
      - 4.6675809141417805e-05
      - -0.0014924635569027215
      - 0.0012159451886777858
  dea2:
    c_ref: 1.1491090389933727e-09
    p:
    - - -3.3325365027314856e-05
      - 0.0010402169057572158
      - -0.002856074121911657
      - 0.002162165304307292
    - - 0.02562751847187635
      - -0.0006181003622893022
      - 0.0011738586522189395
      - -0.001260841624295467
  fit:
    rms_residual_mm:
    - 0.040644165555808076
    - 0.04097740588279904
    samples:
    - 3540
    - 3540
    bag: bags/sine
    camera_frames: 3540
    target: camera pivot distance - 2 l_cr (nominal)
kinematics:
  offsets_m:
    a_1: 0.005188857651311471
    b_1: 0.006839770366362494
    v_1: 0.00819448913117053
    w_1: 0.009718634512176165
    a_2: 0.005449123264457925
    b_2: 0.007159823416812749
    v_2: 0.008139308543801495
    w_2: 0.009589099971090958
  fit:
    frames: 3565
    rms_residual_mm:
    - 0.037374209469577986
    - 0.03757379752980209
    bag: bags/sine
    method: least squares of camera pivot distances (4.5)-(4.7) at camera poses
