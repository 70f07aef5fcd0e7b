# Defaults of every key of a scenario / mission file (architecture.md §7).
# A scenario file overrides any subset; a key that is not listed here is an error.
# Units: SI; angles in degrees only where the key ends in _deg. World frame NED.
duration_s: 60.0          # end of the run; for missions the time-out
dt_s: 0.005               # RK4 sub-step; must divide the tick
tick_hz: 50.0             # servo frame rate: guidance, control and setpoints run once a tick
output_rate_hz: 10.0      # rows per second in trajectory.csv; must divide tick_hz
gait:                     # cruise tail beat
  frequency_hz: 1.0
  amplitude_deg: 20.0
controller:
  type: pid               # pid | smc | ismc | none
  max_offset_deg: 20.0    # saturation of the tail offset
  filter_tau_s: 0.5       # recoil filter on yaw error, yaw rate and sway speed
  transfer_tau_s: 1.0     # decay of the bump left by a run-time controller switch
  pid:                    # designed by `robosalmon identify` on the identified Nomoto model
    kp: 0.301165
    ki: 0.018070
    kd: 0.098881
  smc:                    # Healey-Lienard; k and h are designed from these poles on config/identified_model.yaml
    poles: [-1.2, -1.6]
    eta: 0.1
    phi: 0.4
  ismc:                   # integral SMC on the identified Nomoto model (Fossen 2021, 16.479)
    lambda: 0.25
    k_d: 0.5
    k_sigma: 0.05
    phi_b: 0.1
heading_steps: []         # [{t_s, yaw_deg}] NED heading reference steps
offset_schedule: []       # [{t_s, offset_deg}] open-loop offset steps (controller type none)
waypoints: []             # [{north_m, east_m}] the mission, NED
guidance:
  law: pursuit            # pursuit | lookahead | ilos | alos
  acceptance_radius_m: 1.7
  lookahead_m: 2.0
  ilos_kappa: 0.3
  alos_gamma: 0.02
current:
  model: none             # none | constant | gauss_markov
  speed_m_s: 0.0          # mean speed
  direction_deg: 0.0      # direction the water moves towards, from north
  vertical_deg: 0.0       # angle of attack of the current (3-D); 0 = horizontal
  mu: 0.05                # 1/s, speed process mean reversion (0: random walk)
  sigma: 0.0              # m/s/sqrt(s), speed process noise intensity
  direction_mu: 0.05      # 1/s
  direction_sigma_deg: 0.0  # deg/sqrt(s)
  speed_min_m_s: 0.0
  speed_max_m_s: null     # null: unbounded
  seed: 1
servo:
  profile: default        # default | thesis (thesis needs dt_s <= 0.001)
model:
  eta_t: 0.2              # surge reactive-force calibration
  k_d: 5.0                # hull surge-drag calibration
  thrust: large_amplitude # large_amplitude | small_amplitude
  inertial_recoil: false  # add the tail links' inertial reaction
  tendon_bias_deg: 0.0    # tendon pre-tension bias (turning asymmetry)
  buoyancy_ratio: 1.0     # B / W
initial:
  north_m: 0.0
  east_m: 0.0
  yaw_deg: 0.0
  u_m_s: 0.0
namespace: /robosalmon    # graph only
record: true              # graph only
