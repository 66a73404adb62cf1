# T-Platform Gen. A prototype: thesis Table B.1 (Prechtl et al. 2022), as printed.
# Every entry is {value, unit}; the loader converts to SI and checks dimensions.
name: gena
description: T-Platform Gen. A prototype, thesis Table B.1
parameters:
  a_1:     {value: 15,     unit: mm}
  a_2:     {value: 15,     unit: mm}
  b_1:     {value: -11.50, unit: mm}
  b_2:     {value: -11.50, unit: mm}
  v_1:     {value: 0,      unit: mm}
  v_2:     {value: 0,      unit: mm}
  w_1:     {value: 18,     unit: mm}
  w_2:     {value: 18,     unit: mm}
  l_b:     {value: 92.64,  unit: mm}
  b_top:   {value: 14.55,  unit: mm}
  l_cr1:   {value: 13.54,  unit: mm}
  l_cr2:   {value: 13.71,  unit: mm}
  A:       {value: 14,     unit: mm^2}
  I:       {value: 2.28667, unit: mm^4}
  E:       {value: 1.34,   unit: GPa}
  C_1h:    {value: [220.14, -26.83, 16.99], unit: kPa}
  C_2h:    {value: [220.14, -26.83, 16.99], unit: kPa}
  L_1:     {value: 68.20,  unit: mm}
  L_3:     {value: 47.62,  unit: um}
  R_i:     {value: 0,      unit: mm}
  R_o:     {value: 1.54,   unit: mm}
  alpha_e: {value: 0.74,   unit: "1"}
  eta_b:   {value: 0.72,   unit: "1"}
  eps_0:   {value: 8.85,   unit: pF/m}
  eps_r:   {value: 2.80,   unit: "1"}
  eta_h:   {value: 7.90,   unit: kPa s}
  m_H:     {value: 12,     unit: g}
  J_H:     {value: 1.30,   unit: kg mm^2}
  tau_y:   {value: -5,     unit: N}
  g:       {value: 9.81,   unit: N/kg}
  d_x:     {value: 0,      unit: mN s/m}
  d_y:     {value: 0,      unit: kN s/m}
  d_alpha: {value: 0,      unit: mN m s/rad}
