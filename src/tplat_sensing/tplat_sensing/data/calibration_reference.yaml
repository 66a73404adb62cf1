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
    - - -0.001423514393779105
      - 0.0025911793567107433
      - -0.008936099554743516
      - 0.00508688287782222
    - - 0.02485907054423888
      - -0.001705075399477081
      - 0.00547988597937454
      - -0.003536749286979826
  dea2:
    c_ref: 1.1491090389933727e-09
    p:
    - - -0.0006187661737916382
      - 0.001938256324166488
      - -0.0048866012004267646
      - -0.0004562427984604543
    - - 0.026970302557551888
      - -0.0013966210107092974
      - 0.003215663066112947
      - -0.00021937480623691644
  fit:
    rms_residual_mm:
    - 0.04478755557464959
    - 0.04510144825538937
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
        p00: 2.2986077569962657e-05
        p01: 0.00044290743959275383
        p02: 0.0012666515700546226
        p03: 0.0008948699728848111
        p10: 1.5201029050596468e-05
        p11: 0.0002857380875671695
        p12: 0.0008104061662161871
        p13: 0.0005689569571298514
      max_correlation:
        between:
        - p00
        - p10
        value: -0.998971411200504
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
        p00: 2.5434598594751492e-05
        p01: 0.0005737071171877805
        p02: 0.0017181678657743416
        p03: 0.0012867548196628547
        p10: 1.7463480872802134e-05
        p11: 0.0003835535462012008
        p12: 0.0011365996620724115
        p13: 0.0008437214815013118
      max_correlation:
        between:
        - p03
        - p13
        value: -0.9991576845090363
    bag: bags/sine
    camera_frames: 3540
    target: camera pivot distance - 2 l_cr (l_cr = 3.0827 / 2.2017 mm)
kinematics:
  offsets_m:
    a_1: 0.005321393895557076
    b_1: 0.006973637058127386
    v_1: 0.007898121963454189
    w_1: 0.009588849534732758
    a_2: 0.005621026060266971
    b_2: 0.007548258954688848
    v_2: 0.007576795979632702
    w_2: 0.009503779072464602
  fit:
    frames: 3565
    rms_residual_mm:
    - 0.03744533064113212
    - 0.03748700385628765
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
    method: least squares of camera pivot distances (4.5)-(4.7) at camera poses
dynamics:
  values_si:
    l_cr1: 0.003082727714373823
    l_cr2: 0.0022016638724873254
    d_alpha: 0.0008917308411023816
    tau_y: -13.520071392645432
  use_in_ekf: true
  fit:
    method: multiple shooting of (4.19), 120 segments of 0.25 s; tau_y by (4.21)
    segment_rms_before:
      q_x_mm: 1.1454688030359277
      q_y_mm: 0.27254887644349396
      alpha_deg: 3.7574458771274934
    segment_rms_after:
      q_x_mm: 0.5654691650615772
      q_y_mm: 0.06011101633273133
      alpha_deg: 0.796377298351098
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
      - 6152.848037741375
      - 1290.549897291012
      - 450.15941515620756
      condition_number: 13.668153615328263
      std:
        l_cr1: 0.0013436216055824934
        l_cr2: 0.0009706087168729463
        log10_d_alpha: 0.0045252027742304244
      max_correlation:
        between:
        - l_cr1
        - l_cr2
        value: 0.9104751703173485
    at_bounds: []
    nominal_si:
      l_cr1: 0.0027400000000000002
      l_cr2: 0.0020499999999999997
      d_alpha: 0.0001
      tau_y: -13.37
    seconds: 4.283063007998862
    ekf2_cost_without_with:
    - 28.00822360597319
    - 15.388409148333963
noise:
  method: Nelder-Mead in log10(S_f, S_h) of the squared camera pose error per DoF
    target + 0.05 log(mean NIS / 2)^2 (tplat_sensing.tuning)
  bag: bags/sine
  configs:
  - estimator: ekf2
    integrator: rk4
    rate_hz: 1000.0
    s_f:
    - 1.9010684563808958e-08
    - 1.3924486654809924e-07
    - 0.08665327578375516
    - 5.778093288284939
    s_h:
    - 5.852321058761024e-09
    - 6.218594265475871e-10
    rms_before:
      q_x_mm: 0.8465124869939147
      q_y_mm: 0.11960747437903471
      alpha_deg: 0.47362771190813696
    rms_after:
      q_x_mm: 0.7490837441618488
      q_y_mm: 0.09890919297360072
      alpha_deg: 0.43291810098121536
    mean_nis_after: 1.3645616049477685
    cost_before: 15.388427991390252
    cost_after: 12.046057471490286
    evaluations: 150
    seconds: 13.39563057399937
    data_seconds: 30.0
  - estimator: ekf3
    integrator: sdirk
    rate_hz: 1000.0
    s_f:
    - 4.7047207532978635e-08
    - 4.946941011972893e-09
    - 0.024088704613983564
    - 6.0239827328158344e-05
    - 0.03235680761769571
    - 0.016466784973678667
    s_h:
    - 1.1460001346646432e-10
    - 1.2994610158223472e-10
    rms_before:
      q_x_mm: 0.8270852528745221
      q_y_mm: 0.12394946110259289
      alpha_deg: 0.4415340959057206
    rms_after:
      q_x_mm: 0.5648587732494671
      q_y_mm: 0.08039322719506388
      alpha_deg: 0.32248960423824985
    mean_nis_after: 12.287523357068999
    cost_before: 14.649414159535569
    cost_after: 7.071695148004288
    evaluations: 150
    seconds: 43.459296342000016
    data_seconds: 30.0
