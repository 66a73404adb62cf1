# tplat calibration (written by: tplat calibrate all out/ideal/sine -o src/tplat_sensing/tplat_sensing/data/calibration_ideal.yaml)
# length_map (5.10), kinematics (4.5)-(4.7), dynamics (l_cr, d_alpha: multiple shooting of 4.19;
# tau_y: 4.21) and noise (S_f, S_h of 5.5, tuned per configuration), all from the one bag.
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
    identifiability:
    - parameters:
      - p00
      - p01
      - p02
      - p03
      - p10
      - p11
      - p12
      - p13
      units:
        p00: m
        p01: m
        p02: m
        p03: m
        p10: m
        p11: m
        p12: m
        p13: m
      singular_values:
      - 119.04920022874306
      - 56.24577123877871
      - 9.956732059804697
      - 3.2231024473867547
      - 1.32451849133184
      - 1.014298435607977
      - 0.24042256101717377
      - 0.02615232373314684
      condition_number: 4552.14616657004
      std:
        p00: 1.4180525133837519e-05
        p01: 0.00032091242825436564
        p02: 0.0009927418077772148
        p03: 0.000754747857100546
        p10: 9.925706829882917e-06
        p11: 0.00022202664324932585
        p12: 0.0006866312272421866
        p13: 0.0005224437557643583
      max_correlation:
        between:
        - p03
        - p13
        value: -0.9987680769779185
    - parameters:
      - p00
      - p01
      - p02
      - p03
      - p10
      - p11
      - p12
      - p13
      units:
        p00: m
        p01: m
        p02: m
        p03: m
        p10: m
        p11: m
        p12: m
        p13: m
      singular_values:
      - 126.1659291846083
      - 59.6419056920899
      - 10.48955615812987
      - 2.536380260870496
      - 1.2071015369910418
      - 0.9979747517540087
      - 0.21092146711940252
      - 0.02442558461642367
      condition_number: 5165.318708473197
      std:
        p00: 1.9464714780216815e-05
        p01: 0.0003841479708266683
        p02: 0.001114793037171628
        p03: 0.000801258942826234
        p10: 1.2621218375599863e-05
        p11: 0.00024731778139410257
        p12: 0.0007128958206384332
        p13: 0.0005094488034834147
      max_correlation:
        between:
        - p10
        - p00
        value: -0.9987843931843058
    bag: out/ideal/sine
    camera_frames: 3540
    target: camera pivot distance - 2 l_cr (l_cr = 2.7400 / 2.0500 mm)
kinematics:
  offsets_m:
    a_1: 0.005210061333938634
    b_1: 0.006942284535920797
    v_1: 0.008090131633545975
    w_1: 0.009711570264196842
    a_2: 0.005426245869859248
    b_2: 0.00708177294920144
    v_2: 0.008220673901636834
    w_2: 0.009593962635168827
  fit:
    frames: 3565
    rms_residual_mm:
    - 0.03737497824632944
    - 0.037575452573539905
    bag: out/ideal/sine
    identifiability:
    - parameters:
      - a_1
      - b_1
      - v_1
      - w_1
      units:
        a_1: m
        b_1: m
        v_1: m
        w_1: m
      singular_values:
      - 83.56187958119523
      - 12.113583930509618
      - 0.817098938718379
      - 0.07415026292776325
      condition_number: 1126.9262748616377
      std:
        a_1: 5.832921575136086e-05
        b_1: 0.0003534916278445348
        v_1: 0.0003562697983684669
        w_1: 3.394824904590654e-05
      max_correlation:
        between:
        - v_1
        - b_1
        value: -0.9999084871277683
    - parameters:
      - a_2
      - b_2
      - v_2
      - w_2
      units:
        a_2: m
        b_2: m
        v_2: m
        w_2: m
      singular_values:
      - 83.55955884066661
      - 12.13177333351514
      - 0.7842257068808295
      - 0.07217810977463542
      condition_number: 1157.6856071954219
      std:
        a_2: 4.314439221480626e-05
        b_2: 0.0003676908427196687
        v_2: 0.000362218126943764
        w_2: 7.311677741020739e-05
      max_correlation:
        between:
        - v_2
        - b_2
        value: -0.9997196534859192
    identifiability_with_prior:
    - parameters:
      - a_1
      - b_1
      - v_1
      - w_1
      units:
        a_1: m
        b_1: m
        v_1: m
        w_1: m
      singular_values:
      - 83.56211504476973
      - 12.120654753255641
      - 0.8782369044606313
      - 0.33194996718445996
      condition_number: 251.73105378960747
      std:
        a_1: 3.033583922785665e-05
        b_1: 7.906317418663027e-05
        v_1: 7.954602229569592e-05
        w_1: 3.1685197920775525e-05
      max_correlation:
        between:
        - v_1
        - b_1
        value: -0.9984379277967814
    - parameters:
      - a_2
      - b_2
      - v_2
      - w_2
      units:
        a_2: m
        b_2: m
        v_2: m
        w_2: m
      singular_values:
      - 83.56060978375768
      - 12.133270226676094
      - 0.8489506389933703
      - 0.33329109673268414
      condition_number: 250.71359722152255
      std:
        a_2: 2.9768860592897296e-05
        b_2: 7.964718976892645e-05
        v_2: 7.861841323210774e-05
        w_2: 3.5797327096551474e-05
      max_correlation:
        between:
        - v_2
        - b_2
        value: -0.9948581122293841
    prior_sigma_m: 0.00011547005383792517
    method: 'maximum a posteriori: least squares of camera pivot distances (4.5)-(4.7)
      at camera poses, a Gaussian prior at the offsets'' assembly tolerance (pose.OFFSET_PRIOR_SIGMA)'
dynamics:
  values_si:
    l_cr1: 0.002738452669733678
    l_cr2: 0.0019502505224141763
    d_alpha: 0.00014194909989608982
    tau_y: -13.56613555637696
  use_in_ekf: false
  fit:
    method: multiple shooting of (4.19), 120 segments of 0.25 s; tau_y by (4.21)
    segment_rms_before:
      q_x_mm: 1.543365500195554
      q_y_mm: 0.15244087799399755
      alpha_deg: 3.066655263108627
    segment_rms_after:
      q_x_mm: 0.24430975542574382
      q_y_mm: 0.02489256648677163
      alpha_deg: 0.3525681601563374
    tau_y_q_y_rms_mm: 0.02265267048589802
    identifiability:
      parameters:
      - l_cr1
      - l_cr2
      - log10_d_alpha
      units:
        l_cr1: mm
        l_cr2: mm
        log10_d_alpha: decades
      singular_values:
      - 8208.687976529714
      - 1478.8440040529772
      - 143.23975516797051
      condition_number: 57.30733040491289
      std:
        l_cr1: 0.0005377008293762194
        l_cr2: 0.0003665542724780768
        log10_d_alpha: 0.006239009466032159
      max_correlation:
        between:
        - l_cr1
        - l_cr2
        value: 0.9318315114646611
    at_bounds: []
    nominal_si:
      l_cr1: 0.0027400000000000002
      l_cr2: 0.0020499999999999997
      d_alpha: 0.0001
      tau_y: -13.37
    seconds: 3.5458657259950996
    ekf2_cost_without_with:
    - 0.8873878508531945
    - 5.392789292442169
noise:
  method: Nelder-Mead in log10(S_f, S_h) of the squared camera pose error per DoF
    target + 0.05 log(mean NIS / 2)^2 (tplat_sensing.tuning)
  bag: out/ideal/sine
  configs:
  - estimator: ekf2
    integrator: rk4
    rate_hz: 1000.0
    s_f:
    - 1.0521611756102375e-08
    - 0.0007007763723159758
    - 0.004873319441600673
    - 0.7797213997641931
    s_h:
    - 1.3663798836269319e-09
    - 5.687736978319142e-10
    rms_before:
      q_x_mm: 0.12196581724002148
      q_y_mm: 0.024917064590816593
      alpha_deg: 0.22990479416128595
    rms_after:
      q_x_mm: 0.10422381429216848
      q_y_mm: 0.02375810831564813
      alpha_deg: 0.17017366491006264
    mean_nis_after: 1.9229184166261366
    cost_before: 0.8882406851963611
    cost_after: 0.552091177018552
    evaluations: 150
    seconds: 13.05272343600518
    data_seconds: 30.0
  - estimator: ekf3
    integrator: sdirk
    rate_hz: 1000.0
    s_f:
    - 1.3041295827269757e-10
    - 6.967899818911469e-09
    - 1.600664937505681e-05
    - 0.0030558899110386998
    - 0.0007171739579024123
    - 64.90574889306737
    s_h:
    - 1.9559558731128952e-09
    - 5.442434527885575e-10
    rms_before:
      q_x_mm: 0.1438241641449558
      q_y_mm: 0.031015112490705484
      alpha_deg: 0.26089912738044885
    rms_after:
      q_x_mm: 0.0804885018193606
      q_y_mm: 0.022721993926465053
      alpha_deg: 0.1615199248093303
    mean_nis_after: 2.025672605215007
    cost_before: 1.1874363013236173
    cost_after: 0.4451657077280403
    evaluations: 150
    seconds: 34.18495080299908
    data_seconds: 30.0
