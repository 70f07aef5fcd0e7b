# Turning circle from steady speed (V11): 8 s straight, then a constant 5 deg tail offset.
duration_s: 90.0
initial: {u_m_s: 0.19}
controller: {type: none}
offset_schedule:
  - {t_s: 8.0, offset_deg: 5.0}
