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
    - - -0.0007380589650314354
      - 0.00259117935671091
      - -0.008936099554744009
      - 0.00508688287782256
    - - 0.02485907054423888
      - -0.0017050753994771873
      - 0.0054798859793748515
      - -0.003536749286980036
  dea2:
    c_ref: 1.1491090389933727e-09
    p:
    - - -0.0003154384288169989
      - 0.0019382563241663701
      - -0.004886601200426561
      - -0.0004562427984605439
    - - 0.02697030255755188
      - -0.001396621010709207
      - 0.003215663066112813
      - -0.00021937480623684887
  fit:
    rms_residual_mm:
    - 0.04478755557464952
    - 0.04510144825538948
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
    seconds: 4.391886546000023
    ekf2_cost_without_with:
    - 9.819312117618868
    - 9.958890521919612
noise:
  method: Nelder-Mead in log10(S_f, S_h) of the squared camera pose error per DoF
    target + 0.05 log(mean NIS / 2)^2 (tplat_sensing.tuning)
  bag: bags/sine
  configs:
  - estimator: ekf2
    integrator: rk4
    rate_hz: 1000.0
    s_f:
    - 1.192063696116809e-10
    - 1.1224178869354317e-05
    - 0.028909705472370827
    - 974.01596687129
    s_h:
    - 4.919108297486135e-10
    - 2.3169533931846416e-09
    rms_before:
      q_x_mm: 0.6898686814083903
      q_y_mm: 0.0932190215800832
      alpha_deg: 0.34670873683774994
    rms_after:
      q_x_mm: 0.5242238972667835
      q_y_mm: 0.07133474559085683
      alpha_deg: 0.32275781690231203
    mean_nis_after: 1.9779162685119966
    cost_before: 9.852167863552268
    cost_after: 6.063315294791889
    evaluations: 150
    seconds: 12.458154291998653
    data_seconds: 30.0
  - estimator: ekf3
    integrator: sdirk
    rate_hz: 1000.0
    s_f:
    - 2.680698269524273e-10
    - 2.3203194566967706e-09
    - 0.01663419441078069
    - 0.0013574493493956146
    - 1.2510915609456846e-05
    - 1503.4224684408534
    s_h:
    - 5.2927833077627095e-11
    - 3.577887564714823e-10
    rms_before:
      q_x_mm: 0.6242024480238496
      q_y_mm: 0.0854267321610705
      alpha_deg: 0.36290747884875024
    rms_after:
      q_x_mm: 0.44313292257771625
      q_y_mm: 0.06080964298638627
      alpha_deg: 0.2899695019475571
    mean_nis_after: 7.485172861022293
    cost_before: 8.51087357415816
    cost_after: 4.532988330372883
    evaluations: 150
    seconds: 36.460617792996345
    data_seconds: 30.0
