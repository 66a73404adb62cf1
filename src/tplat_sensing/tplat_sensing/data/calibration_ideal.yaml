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
    method: least squares of camera pivot distances (4.5)-(4.7) at camera poses
dynamics:
  values_si:
    l_cr1: 0.002739958193936006
    l_cr2: 0.0019507592869236353
    d_alpha: 0.0001533823373247102
    tau_y: -13.56613555637696
  use_in_ekf: false
  fit:
    method: multiple shooting of (4.19), 120 segments of 0.25 s; tau_y by (4.21)
    segment_rms_before:
      q_x_mm: 1.4994031350198158
      q_y_mm: 0.14902567100435998
      alpha_deg: 3.1270718385293454
    segment_rms_after:
      q_x_mm: 0.15000015155733878
      q_y_mm: 0.02329471755747424
      alpha_deg: 0.2543333984630956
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
      - 8113.29531897125
      - 1474.3248360228658
      - 154.76398996590288
      condition_number: 52.42366341652697
      std:
        l_cr1: 0.0003690842073839894
        l_cr2: 0.00025429623946589687
        log10_d_alpha: 0.003968713387902841
      max_correlation:
        between:
        - l_cr2
        - l_cr1
        value: 0.9322692576056596
    at_bounds: []
    nominal_si:
      l_cr1: 0.0027400000000000002
      l_cr2: 0.0020499999999999997
      d_alpha: 0.0001
      tau_y: -13.37
    seconds: 3.1675240080003277
    ekf2_cost_without_with:
    - 0.8115831907635875
    - 2.1165046367556326
noise:
  method: Nelder-Mead in log10(S_f, S_h) of the squared camera pose error per DoF
    target + 0.05 log(mean NIS / 2)^2 (tplat_sensing.tuning)
  bag: out/ideal/sine
  configs:
  - estimator: ekf2
    integrator: rk4
    rate_hz: 1000.0
    s_f:
    - 4.142220529632562e-09
    - 6.454963090082466e-05
    - 0.004989936700260699
    - 279.04259491790674
    s_h:
    - 1.0139263450193078e-09
    - 7.547516368258788e-10
    rms_before:
      q_x_mm: 0.1548834698426896
      q_y_mm: 0.03534462185407329
      alpha_deg: 0.16509181091356298
    rms_after:
      q_x_mm: 0.06988876521181862
      q_y_mm: 0.023709224188289888
      alpha_deg: 0.15433044796997977
    mean_nis_after: 2.0154060256696256
    cost_before: 0.8130709476923185
    cost_after: 0.3990098981181192
    evaluations: 150
    seconds: 11.751131257002271
    data_seconds: 30.0
  - estimator: ekf3
    integrator: sdirk
    rate_hz: 1000.0
    s_f:
    - 1.3673864631809548e-09
    - 1.3093712679773086e-09
    - 0.0001502904532331197
    - 0.0051178459308412905
    - 5.599783897600009e-05
    - 252.13013492503907
    s_h:
    - 9.082869618823079e-10
    - 8.062303611313484e-10
    rms_before:
      q_x_mm: 0.10790137162413121
      q_y_mm: 0.02503995479200574
      alpha_deg: 0.18101049623402693
    rms_after:
      q_x_mm: 0.06807183366065143
      q_y_mm: 0.023714089354326666
      alpha_deg: 0.1500799090750736
    mean_nis_after: 1.9914116299870415
    cost_before: 0.6183767910393069
    cost_after: 0.380643556506544
    evaluations: 150
    seconds: 37.751670903999184
    data_seconds: 30.0
