# T-Platform Gen. B prototype: thesis Table B.2 (Prechtl et al. 2024), as printed.
# Every entry is {value, unit}; the loader converts to SI and checks the unit's
# dimension against the field. Readings of the table's ambiguous entries are in
# docs/design-notes.md (section "Parameters").
name: genb
description: T-Platform Gen. B prototype, thesis Table B.2
parameters:
  a_1:     {value: 5.25,   unit: mm}        # bottom-left horizontal mounting offset
  a_2:     {value: 5.25,   unit: mm}        # bottom-right horizontal mounting offset
  b_1:     {value: 7.02,   unit: mm}        # bottom-left vertical mounting offset
  b_2:     {value: 7.02,   unit: mm}        # bottom-right vertical mounting offset
  v_1:     {value: 8.16,   unit: mm}        # top-left vertical mounting offset
  v_2:     {value: 8.16,   unit: mm}        # top-right vertical mounting offset
  w_1:     {value: 9.65,   unit: mm}        # top-left horizontal mounting offset
  w_2:     {value: 9.65,   unit: mm}        # top-right horizontal mounting offset
  l_b:     {value: 53.32,  unit: mm}        # beam length
  b_top:   {value: 5.0,    unit: mm}        # beam upper mounting offset
  l_cr1:   {value: 2.74,   unit: mm}        # left DE length offset (passive clamp region)
  l_cr2:   {value: 2.05,   unit: mm}        # right DE length offset
  A:       {value: 1.88,   unit: mm^2}      # beam cross-sectional area
  I:       {value: 0.00352, unit: mm^4}     # beam second moment of area
  E:       {value: 210,    unit: GPa}       # beam Young's modulus
  C_1h:    {value: [380.43, 84.16, -51.70], unit: kPa}   # left DE Yeoh coefficients C_11..C_13
  C_2h:    {value: [248.08, 111.03, -0.02], unit: kPa}   # right DE Yeoh coefficients C_21..C_23
  L_1:     {value: 25.61,  unit: mm}        # DE undeformed length (both DEAs)
  L_3:     {value: 50,     unit: um}        # DE layer thickness
  R_i:     {value: 0,      unit: mm}        # DE inner radius
  R_o:     {value: 1.58,   unit: mm}        # DE outer radius
  alpha_e: {value: 0.78,   unit: "1"}       # axial electrode coverage alpha_e1 (both DEAs)
  eta_b:   {value: 0.74,   unit: "1"}       # circumferential electrode coverage (volume ratio of region b)
  eps_0:   {value: 8.85,   unit: pF/m}      # vacuum permittivity (as printed)
  eps_r:   {value: 2.80,   unit: "1"}       # DE relative permittivity
  eta_h:   {value: 19.23,  unit: kPa s}     # DE damping coefficient, used as eta_1 = eta_2 of (4.15)
  m_H:     {value: 12,     unit: g}         # rigid top plate mass
  J_H:     {value: 2.37,   unit: kg mm^2}   # rigid top plate moment of inertia
  tau_y:   {value: -13.37, unit: N}         # 2-DoF model equivalent axial force (4.21)
  g:       {value: 9.81,   unit: N/kg}      # gravitational acceleration
  d_x:     {value: 0.10,   unit: mN s/m}    # damping in x
  d_y:     {value: 0.10,   unit: kN s/m}    # damping in y (printed in kN s/m; kept)
  d_alpha: {value: 0.10,   unit: mN m s/rad} # damping in alpha (table prints mN s/rad; read as mN m s/rad)
