# A vehicle that is not the default one (eta_T, k_D and the tendon bias all off the shipped
# calibration): the README's fit workflow swims it as a stand-in for the fish in the tank, and
# `robosalmon fit` finds these values back from its bag without being given them.
model:
  eta_t: 0.26
  k_d: 4.2
  tendon_bias_deg: 1.5
