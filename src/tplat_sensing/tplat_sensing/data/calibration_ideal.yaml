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
    - - 7.50559753659671e-06
      - 0.00013500189414496794
      - -7.996770473039782e-05
      - -0.00018274755337566444
    - - 0.025601287249835385
      - -8.858470525963974e-05
      - -0.0004541167893510193
      - 0.00014216841401098408
  dea2:
    c_ref: 1.1491090389933727e-09
    p:
    - - -1.6917761254181932e-05
      - 7.968610931667975e-05
      - 5.310698824329412e-05
      - 7.117526234304217e-05
    - - 0.025616943345779086
      - -3.7715763462642895e-06
      - -0.0006796576142865371
      - 6.737407099459307e-05
  fit:
    form: parasitic
    rms_residual_mm:
    - 0.04072375046255169
    - 0.04101812175059383
    samples:
    - 3540
    - 3540
    parasitic_c_over_c_ref:
    - -0.0002729471184432155
    - -0.0007702933556175802
    identifiability_with_prior:
    - parameters:
      - d0
      - d1
      - d2
      - d3
      - a0
      - a1
      - a2
      - a3
      units:
        d0: m
        d1: m
        d2: m
        d3: m
        a0: m
        a1: m
        a2: m
        a3: m
      singular_values:
      - 119.06461810050477
      - 56.25344709756067
      - 9.960698432488437
      - 3.240110293286618
      - 1.3640337255511992
      - 1.0463746184144493
      - 0.412942884209723
      - 0.32786905119466203
      condition_number: 363.14686508734815
      std:
        d0: 1.305854429611555e-05
        d1: 6.213473896759772e-05
        d2: 8.207437072600896e-05
        d3: 8.069645147645087e-05
        a0: 9.142017072382453e-06
        a1: 4.5109233092089295e-05
        a2: 6.691646071005053e-05
        a3: 6.273665743951155e-05
      max_correlation:
        between:
        - d0
        - a0
        value: -0.9973657961404164
    - parameters:
      - d0
      - d1
      - d2
      - d3
      - a0
      - a1
      - a2
      - a3
      units:
        d0: m
        d1: m
        d2: m
        d3: m
        a0: m
        a1: m
        a2: m
        a3: m
      singular_values:
      - 126.2101500073279
      - 59.66314262583887
      - 10.495559254481774
      - 2.5589508390149
      - 1.2431871694455505
      - 1.0405158957499814
      - 0.4059858275461773
      - 0.3391695179348616
      condition_number: 372.11525014334245
      std:
        d0: 1.735768312763007e-05
        d1: 6.761384431231583e-05
        d2: 8.273615675492625e-05
        d3: 8.105682542667001e-05
        a0: 1.1254341404806233e-05
        a1: 4.633907701511486e-05
        a2: 6.598194809272151e-05
        a3: 5.3634337630435994e-05
      max_correlation:
        between:
        - d0
        - a0
        value: -0.9984722519280216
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
    deviation_sigma_m: 0.0001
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
    seconds: 3.1843897640028445
    ekf2_cost_without_with:
    - 0.8966658209586253
    - 5.395893718785128
noise:
  method: Nelder-Mead in log10(S_f, S_h) of the squared camera pose error per DoF
    target + 0.05 log(mean NIS / 2)^2 (tplat_sensing.tuning)
  bag: out/ideal/sine
  configs:
  - estimator: ekf2
    integrator: rk4
    rate_hz: 1000.0
    s_f:
    - 7.781809376291341e-09
    - 0.0007364294724314915
    - 0.005000321310171288
    - 1.8690471036733332
    s_h:
    - 1.3732483140861303e-09
    - 5.562339013356021e-10
    rms_before:
      q_x_mm: 0.12268716836524171
      q_y_mm: 0.024898190578046896
      alpha_deg: 0.2311829608651916
    rms_after:
      q_x_mm: 0.1033656699282723
      q_y_mm: 0.023629464159482305
      alpha_deg: 0.16993997207876244
    mean_nis_after: 1.9345695007940014
    cost_before: 0.8975377900012647
    cost_after: 0.5477262433898518
    evaluations: 150
    seconds: 9.91460483800256
    data_seconds: 30.0
  - estimator: ekf3
    integrator: sdirk
    rate_hz: 1000.0
    s_f:
    - 2.9423667509794206e-09
    - 6.321514013503569e-09
    - 1.4493324147099543e-05
    - 0.002838845157453415
    - 0.00041669723798392814
    - 58.24559592590387
    s_h:
    - 1.9270177019867335e-09
    - 5.047549959708501e-10
    rms_before:
      q_x_mm: 0.14439721575487305
      q_y_mm: 0.03099337885613578
      alpha_deg: 0.26191443401416753
    rms_after:
      q_x_mm: 0.0803699303920966
      q_y_mm: 0.022691290194457762
      alpha_deg: 0.16184451291425736
    mean_nis_after: 2.1578857703016516
    cost_before: 1.1957784978704151
    cost_after: 0.446167852894642
    evaluations: 150
    seconds: 36.77140694300033
    data_seconds: 30.0
