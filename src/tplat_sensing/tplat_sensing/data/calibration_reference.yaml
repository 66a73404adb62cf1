# tplat calibration (written by: tplat calibrate all bags/sine -o src/tplat_sensing/tplat_sensing/data/calibration_reference.yaml)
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
    - - -0.0007291583850363712
      - -0.0003938904160624202
      - -0.00046578044821328095
      - -0.00041455177314175476
    - - 0.024853246595793282
      - 0.00021888745934527305
      - 2.8424146320644014e-05
      - 3.035807901759847e-06
  dea2:
    c_ref: 1.1491090389933727e-09
    p:
    - - -0.0003218500157951517
      - -0.0005780041085754994
      - -0.0006727870272275201
      - -0.0006531973498603552
    - - 0.026974456871493344
      - 0.00036166865888400654
      - 0.00011015189637814815
      - 0.0001685908797873286
  fit:
    form: parasitic
    rms_residual_mm:
    - 0.04515417609485755
    - 0.04607078947849195
    samples:
    - 3540
    - 3540
    parasitic_c_over_c_ref:
    - 0.038178148608512895
    - 0.019011955251967822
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
      - 123.83628538706773
      - 58.426676837317636
      - 10.307097527455921
      - 2.430618622136034
      - 1.18196043156359
      - 1.0608989585883986
      - 0.4583655976386248
      - 0.3930959283614708
      condition_number: 315.02815585816563
      std:
        d0: 1.9957273546624014e-05
        d1: 6.713514991775883e-05
        d2: 7.843396793882309e-05
        d3: 7.762535571046942e-05
        a0: 1.3543310827777063e-05
        a1: 4.8258709214307166e-05
        a2: 6.767711382261572e-05
        a3: 5.386296125811269e-05
      max_correlation:
        between:
        - d0
        - a0
        value: -0.9985896133283826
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
      - 121.65722790108806
      - 57.27947955087795
      - 10.118275895676133
      - 1.9119669160617838
      - 1.1300972977506394
      - 0.769026544970304
      - 0.43967664069582785
      - 0.3956173228982082
      condition_number: 307.5123885118405
      std:
        d0: 2.300578997738512e-05
        d1: 7.18094685685178e-05
        d2: 8.252777881507574e-05
        d3: 8.497589927857494e-05
        a0: 1.600936650212579e-05
        a1: 5.236171377022137e-05
        a2: 7.469888971793491e-05
        a3: 5.820572303007809e-05
      max_correlation:
        between:
        - d0
        - a0
        value: -0.9988581084829794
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
      - 126.0065566508291
      - 59.452994888588215
      - 10.483676952216184
      - 2.3554056173448212
      - 1.137355222133951
      - 0.9911553741623638
      - 0.20357255553825276
      - 0.02359337293608412
      condition_number: 5340.76060223303
      std:
        p00: 2.298607756996262e-05
        p01: 0.00044290743959275313
        p02: 0.0012666515700546206
        p03: 0.0008948699728848097
        p10: 1.5201029050596444e-05
        p11: 0.00028573808756716907
        p12: 0.000810406166216186
        p13: 0.0005689569571298505
      max_correlation:
        between:
        - p00
        - p10
        value: -0.9989714112005041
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
      - 122.72882632676351
      - 57.78468039797493
      - 10.20323337215108
      - 1.8510254845358705
      - 1.0941679839290748
      - 0.6452944179832247
      - 0.13012396502965715
      - 0.017113598474143843
      condition_number: 7171.421399899554
      std:
        p00: 2.5434598594751556e-05
        p01: 0.0005737071171877821
        p02: 0.001718167865774346
        p03: 0.001286754819662858
        p10: 1.7463480872802178e-05
        p11: 0.0003835535462012018
        p12: 0.0011365996620724143
        p13: 0.0008437214815013138
      max_correlation:
        between:
        - p03
        - p13
        value: -0.9991576845090363
    deviation_sigma_m: 0.0001
    bag: bags/sine
    camera_frames: 3540
    target: camera pivot distance - 2 l_cr (l_cr = 2.7400 / 2.0500 mm)
kinematics:
  offsets_m:
    a_1: 0.0052914152319683905
    b_1: 0.006868671545781061
    v_1: 0.008006206106016867
    w_1: 0.009608162856159563
    a_2: 0.005495584856043944
    b_2: 0.007010304641639408
    v_2: 0.008130212270842277
    w_2: 0.009520767511924313
  fit:
    frames: 3565
    rms_residual_mm:
    - 0.0374464315594555
    - 0.03750499183338927
    bag: bags/sine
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
      - 83.84075546451423
      - 10.024055983489514
      - 0.493820086703021
      - 0.045213289278378296
      condition_number: 1854.338775228375
      std:
        a_1: 7.231210894362109e-05
        b_1: 0.000584311920695039
        v_1: 0.0005843611835537853
        w_1: 6.570527533357557e-05
      max_correlation:
        between:
        - v_1
        - b_1
        value: -0.9999209339526246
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
      - 83.83578382482334
      - 10.065814004997065
      - 0.48768363809480625
      - 0.05376786091084936
      condition_number: 1559.217391293073
      std:
        a_2: 6.754322135866224e-05
        b_2: 0.000491803564097276
        v_2: 0.0004880892061684498
        w_2: 8.888535475648855e-05
      max_correlation:
        between:
        - b_2
        - v_2
        value: -0.9996522512950853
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
      - 83.84194036541001
      - 10.024635185277138
      - 0.5908628060797994
      - 0.3273065208669426
      condition_number: 256.15725633371545
      std:
        a_1: 4.070953624124481e-05
        b_1: 8.078976538900097e-05
        v_1: 8.075903106977999e-05
        w_1: 4.931069658087341e-05
      max_correlation:
        between:
        - b_1
        - v_1
        value: -0.9970037587034428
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
      - 83.83999329052419
      - 10.04114617227018
      - 0.5872407028864755
      - 0.3280619535346881
      condition_number: 255.56146449533122
      std:
        a_2: 4.041848844734034e-05
        b_2: 8.070046588057226e-05
        v_2: 8.033993222471899e-05
        w_2: 5.089412280359575e-05
      max_correlation:
        between:
        - b_2
        - v_2
        value: -0.9905723991318142
    prior_sigma_m: 0.00011547005383792517
    method: 'maximum a posteriori: least squares of camera pivot distances (4.5)-(4.7)
      at camera poses, a Gaussian prior at the offsets'' assembly tolerance (pose.OFFSET_PRIOR_SIGMA)'
dynamics:
  values_si:
    l_cr1: 0.0030731341005834577
    l_cr2: 0.002195012700285098
    d_alpha: 0.0007432141102282777
    tau_y: -13.520071392645432
  use_in_ekf: false
  fit:
    method: multiple shooting of (4.19), 120 segments of 0.25 s; tau_y by (4.21)
    segment_rms_before:
      q_x_mm: 1.2465939565581077
      q_y_mm: 0.2618919647268296
      alpha_deg: 3.201213220895532
    segment_rms_after:
      q_x_mm: 0.43078723565756705
      q_y_mm: 0.046921970170652375
      alpha_deg: 0.7579452582761057
    tau_y_q_y_rms_mm: 0.02174621560874075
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
      - 6335.824289474536
      - 1236.6423906040789
      - 401.1012644005045
      condition_number: 15.796071595396764
      std:
        l_cr1: 0.0012482085910260092
        l_cr2: 0.0008720195018927624
        log10_d_alpha: 0.004437018045469667
      max_correlation:
        between:
        - l_cr2
        - l_cr1
        value: 0.9218123599188116
    at_bounds: []
    nominal_si:
      l_cr1: 0.0027400000000000002
      l_cr2: 0.0020499999999999997
      d_alpha: 0.0001
      tau_y: -13.37
    seconds: 4.284481940998376
    ekf2_cost_without_with:
    - 9.8121727206691
    - 9.947016372881766
noise:
  method: Nelder-Mead in log10(S_f, S_h) of the squared camera pose error per DoF
    target + 0.05 log(mean NIS / 2)^2 (tplat_sensing.tuning)
  bag: bags/sine
  configs:
  - estimator: ekf2
    integrator: rk4
    rate_hz: 1000.0
    s_f:
    - 2.493237647356693e-09
    - 8.165983370027693e-06
    - 0.025384193752844886
    - 842.9664953457932
    s_h:
    - 2.919415345869022e-10
    - 2.2777558682212236e-09
    rms_before:
      q_x_mm: 0.6891097702547907
      q_y_mm: 0.09280913942344875
      alpha_deg: 0.3489378754911104
    rms_after:
      q_x_mm: 0.5171436077772551
      q_y_mm: 0.06990869319438153
      alpha_deg: 0.3232747194346138
    mean_nis_after: 2.509294224696967
    cost_before: 9.846699026475891
    cost_after: 5.93147968493342
    evaluations: 150
    seconds: 9.22533926199685
    data_seconds: 30.0
  - estimator: ekf3
    integrator: sdirk
    rate_hz: 1000.0
    s_f:
    - 1.4715294463369107e-10
    - 3.701888667850967e-09
    - 0.0052609420393242845
    - 0.004080938373149636
    - 0.00014207140102390822
    - 161.7412914042948
    s_h:
    - 7.852292981795192e-11
    - 5.510617247785125e-10
    rms_before:
      q_x_mm: 0.6232165764469996
      q_y_mm: 0.08495197015716066
      alpha_deg: 0.36438661548509976
    rms_after:
      q_x_mm: 0.4486307738984785
      q_y_mm: 0.06028148784687147
      alpha_deg: 0.2878021451190475
    mean_nis_after: 6.3686054645756425
    cost_before: 8.497116727310235
    cost_after: 4.571108305853759
    evaluations: 150
    seconds: 32.519212900999264
    data_seconds: 30.0
