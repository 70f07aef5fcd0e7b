# Tail servo (Hitec HS-5645MG on the Pololu Micro Serial Servo Controller) calibration:
# pulse width (us) <-> servo angle (rad) <-> PIC pot reading (ADC counts), hardware.md §3.
# Read by robosalmon_ros/board/servo_calibration.py (calibration_from_mapping); every key of the
# file must be one it knows. Angle convention: TailState.servo_angle_rad, positive = starboard
# tendon pulled.
#
#   pulse_us = neutral_us + us_per_rad * angle_rad      clamped to [min_us, max_us]
#   adc      = adc_at_neutral + adc_per_rad * angle_rad
#
# NOTHING HERE IS MEASURED YET. These are the datasheet and convention defaults; replace the file
# with the output of `robosalmon calibrate-servo` (a slow command-4 sweep against the pot) before
# trusting measured angles on the bench.
#
# Assumed:
#   - neutral 1500 us: Hitec's "+pulse width control, 1500 us neutral".
#   - 10 us/deg = 1/radians(0.1) = 572.958 us/rad: Hitec's classic ~0.1 deg/us (+-40..45 deg for
#     +-400 us); the HS-5645MG's exact value varies by production lot (hardware.md §3). The sign
#     (a longer pulse pulls the starboard tendon) is assumed too: check it on the bench.
#   - limits 1000..2000 us = +-500 us = +-50.0 deg of servo travel. They cover the
#     tail_servo_driver's default setpoint limit max_angle_deg = 45 (+-450 us, 1050..1950 us,
#     the PulseMapping defaults of core/servo.py) with 5 deg to spare, and assume the mechanical
#     end stops of the tail lie at or beyond +-55 deg (<= 950 us and >= 2050 us), i.e. a margin of
#     >= 50 us inside them. The servo itself reaches ~600..2400 us (user reports, unverified).
#   - pot: 270 deg of electrical travel over 1023 counts, 1023 / radians(270) = 217.087
#     counts/rad (~0.26 deg per count), centred at 512 at neutral, counting up to starboard.
#     At the limits it reads 512 -+ 189.4 = 322.6 .. 701.4 counts, well inside 0..1023.
neutral_us: 1500.0
us_per_rad: 572.958
min_us: 1000.0
max_us: 2000.0
adc_at_neutral: 512.0
adc_per_rad: 217.087
fitted_from: 'defaults (Hitec 1500 us / 0.1 deg per us, a 270 deg pot); not measured'
