# Modified pull-out manoeuvre (V13): from rest 10 s straight, 5 s with a 10 deg offset, 10 s straight.
duration_s: 25.0
controller: {type: none}
offset_schedule:
  - {t_s: 0.0, offset_deg: 0.0}
  - {t_s: 10.0, offset_deg: 10.0}
  - {t_s: 15.0, offset_deg: 0.0}
