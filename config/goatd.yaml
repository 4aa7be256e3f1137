# goatd configuration: the documented default for the real GOAT robot.
# Units are SI throughout (m, s, rad, A); motor units exist only inside the drivers.
# Check a file with:  goatd check-config config/goatd.yaml   (prints the resolved config, or every problem)

robot:                         # who this robot is
  id: goat-01                  # robot name; Zenoh keys are goat/<id>/... (letters, digits, '-' and '_')

motors:                        # the Dynamixel Protocol 2.0 bus (XM430-W350 motors)
  port: /dev/dynamixel         # serial device; systemd/99-goat-serial.rules makes this symlink for the U2D2
  baudrate: 1000000            # bit/s; every motor must already be set to it (SDK accepts 9600 ... 4000000; 4000000 for 200 Hz)
  latency_timer_s: 0.001       # s; USB-serial latency timer (udev sets the FTDI's to 1 ms); sizes reply timeouts
  reply_margin_s: 0.004        # s; slack on each reply timeout for host scheduling jitter (0-0.05; SDK stock: 2 ms + 32 ms)
  retries: 2                   # extra attempts of a failed read within one control tick, as read_budget_s allows
  read_budget_s: 0.03          # s; most a failing read may take (retries, fallback, diagnosis): one retry at 20 Hz; goatd run caps it at 0.8 of the period
  bus_watchdog_s: 0.1          # s; motors stop their wheels if the bus is silent this long (20 ms steps, 0.02-2.54)
  allowed_model_numbers: [1020]  # model numbers accepted at bring-up (1020 = XM430-W350); others are refused
  wheels:                      # four wheel motors, velocity mode
    radius_m: 0.18             # m; spoke-tip radius (0.4 m/s top speed needs >= 0.083 m at the motor's 46 rpm)
    velocity_limit_rad_s: 4.79 # rad/s; Velocity Limit written at bring-up (4.79 rad/s = 200 x 0.229 rpm)
    front_left:  {id: 11, sign: -1}   # Dynamixel ID; sign +1/-1 turns the motor's positive direction into forward
    rear_left:   {id: 12, sign: -1}   # left wheels turn the other way to drive forward
    rear_right:  {id: 13, sign: 1}    # Dynamixel ID and direction sign, as above
    front_right: {id: 14, sign: 1}    # the paper's "malfunctioning" wheel in the broken-wheel experiment
  winches:                     # two winch motors, extended-position mode; they morph the frame
    spool_radius_m: 0.02       # m; radius of the spool the tendon winds on
    keep_torque_on_close: true # keep winch torque when goatd stops (false lets the frame spring back)
    left:                      # left winch
      id: 21                   # Dynamixel ID
      sign: 1                  # +1/-1: turns the motor's positive direction into paying tendon out
      zero_position_rad: 0.0   # rad; calibrated multi-turn angle at which the tendon has zero_length_m (redo after a power cycle)
      zero_length_m: 0.30      # m; tendon length at that angle
    right:                     # right winch
      id: 22                   # Dynamixel ID
      sign: 1                  # +1/-1: turns the motor's positive direction into paying tendon out
      zero_position_rad: 0.0   # rad; calibrated multi-turn angle at which the tendon has zero_length_m
      zero_length_m: 0.30      # m; tendon length at that angle

imu:                           # the payload IMU: an Xsens MTi over Xbus (MTData2)
  port: /dev/imu               # serial device; systemd/99-goat-serial.rules makes this symlink
  baudrate: 115200             # bit/s; must carry rate_hz frames of 88 bytes (115200 carries up to ~130 Hz)
  rate_hz: 100                 # Hz; MTData2 output rate requested at start (1-400, and within the baud rate)
  configure: true              # send GoToConfig / SetOutputConfiguration / GoToMeasurement at start
  ack_timeout_s: 0.5           # s; wait for each configuration acknowledgement

zenoh:                         # the Zenoh session: telemetry out, commands in (README, Security)
  mode: peer                   # peer (direct to others), client (through a router) or router
  connect: []                  # endpoints to connect to, e.g. [tls/192.168.1.10:7447]
  listen: [tls/0.0.0.0:7447]   # endpoints to listen on; operators connect here (mutual TLS only)
  observe: [tls/127.0.0.1:7447]  # where goatd sub / goatd record on the robot connect (the daemon's port is its own)
  multicast_scouting: false    # operators connect to listen's endpoint; true: also found by UDP multicast
  tls:                         # mutual TLS: the robot's certificate and the CA its operators' come from (goatd keys)
    ca: /etc/goatd/keys/ca.pem            # the CA certificate that signed the robot's and every operator's
    certificate: /etc/goatd/keys/robot.pem  # the robot's certificate (its SAN: the names operators connect to)
    private_key: /etc/goatd/keys/robot.key  # its key: mode 0640, group goatd (goatd keys --group goatd)
  usrpwd: null                 # instead of tls: {users_file, user, password_file}; login only, not encrypted
  operators: [operator, robot-goat-01]  # certificate Common Names allowed to command the robot and read its config (robot-<id>: the robot's own, the bridge's)
  readers: []                  # Common Names allowed to read telemetry only; []: every peer with a certificate

control:                       # the control loop: feedforward PID (paper eqs. 2-3), width W (eq. 5), mixing (eq. 4), limits
  rate_hz: 20.0                # Hz; loop rate on absolute deadlines (the paper's 20 Hz; 1-200; 100 and 200 hold)
  pid_enabled: true            # false: feed-forward only (wheels get the command as is), the paper's "without PID"
  pid_reference_rate_hz: 20.0  # Hz; ki, kd and wind_down are per step at this rate; other rates rescale by dt
  profile: paper               # PID gains in force: paper (eq. 3 as published, the default) or tuned, from profiles below
  profiles:                    # named gain sets kp / ki / kd, per step at pid_reference_rate_hz; integral_limit: anti-windup; wind_down: alpha
    paper:                     # the paper's gains
      forward: {kp: 1.0, ki: 0.0, kd: 0.1, integral_limit: 0.2}   # forward velocity (paper: 1 / 0 / 0.1); integral term <= 0.2 m/s
      yaw: {kp: 1.0, ki: 0.01, kd: 0.01, integral_limit: 0.5}     # yaw rate (paper: 1 / 0.01 / 0.01); integral term <= 0.5 rad/s
      wind_down: 0.9975        # alpha of eq. 3 (past errors decay by alpha per step: 20 s); not in the paper, calibrated on its yaw result
    tuned:                     # make tune's yaw gains (bench/tune.py, seeded; reports/tune/), the paper's forward gains
      forward: {kp: 1.0, ki: 0.0, kd: 0.1, integral_limit: 0.2}   # forward velocity: the paper's gains
      yaw: {kp: 5.0, ki: 0.427, kd: 0.00101, integral_limit: 0.5}  # yaw rate: make tune's winner (K_p on its search bound)
      wind_down: 0.95          # alpha the tuning ran with (1 s)
  forward: null                # replaces the profile's forward gains, all four keys as above; null: the profile's
  yaw: null                    # replaces the profile's yaw gains, all four keys as above; null: the profile's
  wind_down: null              # replaces the profile's alpha of eq. 3 (0-1; 1 = plain sum); null: the profile's
  derivative_filter_s: 0.0     # s; low-pass time constant on the derivative (of the measurement); 0 = none, as the paper
  zero_command_idle: true      # both commands zero: PID output zero and integral cleared (no creep on estimator bias)
  integral_reset_on_sign_change: true  # a command changing sign (or to/from zero) restarts that loop's integral (no turn tail after a turn)
  heading_hold: false          # true: driving with a zero yaw command, also hold the heading integrated from the estimated yaw rate
  heading_gain_per_s: 1.0      # 1/s; k_h: heading hold adds -k_h x heading error (rad) to the yaw command (rad/s)
  heading_max_error_rad: 0.5   # rad; the accumulated heading error is clamped to +-this
  heading_max_correction_rad_s: 0.3  # rad/s; heading hold's yaw-rate correction is clamped to +-this
  heading_line_gain_rad_m: 1.0  # rad/m; k_y: heading hold also steers back to its start line (held heading shifted by -k_y x the offset); 0: heading alone
  heading_max_cross_track_m: 1.0  # m; heading hold's dead-reckoned offset from its start line is clamped to +-this
  heading_yaw_threshold_rad_s: 0.02  # rad/s; |yaw command| below this counts as zero (heading held); at or above: hold dropped
  gyro_correction_s: 1.0       # s; each of two low-pass stages by which the estimated rotation about the vertical follows the payload gyro's slow part (95 % of a step in 4.7 s); 0: the network alone
  gyro_correction_max_rad_s: 0.3  # rad/s; the gyro correction is clamped to +-this
  width_mode: estimated        # W for mixing: estimated (eq. 5 from the frame points) or fixed (fixed_width_m)
  fixed_width_m: 0.5           # m; W in fixed mode (the paper's comparison: 0.5 m, the rover's width)
  fallback_width_m: 0.5        # m; W when the estimate is bad and no good one was seen yet (else the last good one)
  min_width_m: 0.1             # m; estimates of W below this are rejected as implausible
  max_width_m: 1.5             # m; estimates of W above this are rejected as implausible
  max_lin_m_s: 0.4             # m/s; forward speed commands are clamped to +-this
  max_yaw_rad_s: 1.0           # rad/s; yaw rate commands are clamped to +-this
  max_wheel_speed_m_s: null    # m/s; rim speed limit after mixing; null = motors.wheels.velocity_limit_rad_s x radius_m
  max_accel_m_s2: 1.0          # m/s^2; a wheel's command changes by at most this x dt per tick (also the stop ramp)
  command_timeout_s: 0.5       # s; no velocity command this long: wheels ramp to zero, fault flagged
  imu_stale_s: 0.05            # s; IMU sample older than this: flagged stale
  imu_stop_s: 0.25             # s; IMU sample older than this: wheels ramp to zero until samples return
  read_grace_s: 0.012         # s; a failed or missed motor read this soon after a good one keeps the last goals (0: hold at once)
  morph_rate_m_s: 0.05         # m/s; winch targets move towards a morph command at most this fast, per tendon
  min_tendon_m: 0.5            # m; shortest tendon length a morph command may ask for
  max_tendon_m: 1.8            # m; longest tendon length a morph command may ask for
  shapes:                      # named shapes for cmd/morph, as tendon lengths [left, right] in m (the simulated robot's)
    circle: [1.726, 1.726]     # m; (A) circle, the rods alone hold the ring (W 0.70 m in the simulation)
    rover: [1.12, 1.12]        # m; (B) rover (W 0.50 m)
    intermediate: [0.8, 0.8]   # m; (D) intermediate saddle
    sphere: [0.63, 0.63]       # m; (C) sphere

daemon:                        # goatd run: the estimator artefact, fault recovery
  estimator: policy/goat_estimator.pt  # the estimator artefact (goatd train writes it); relative: from goatd's checkout
  reboot_on_hardware_error: false  # true: reboot a motor reporting a hardware error; false: wheels stay stopped, error reported
  reboot_interval_s: 10.0      # s; least time between automatic reboots of one motor
  realtime_priority: 20        # SCHED_FIFO priority of the control loop (1..50, the unit's LimitRTPRIO); 0: normal; refused: normal, in diag
  estimator_every_tick: true   # step the estimator every tick; false: at its training rate (20 Hz) in a faster loop, outputs held (no better at 200 Hz)
  read_ahead_s: 0.0            # s; start each tick's motor read this long before its deadline (<= half the period; 0.0015 for 200 Hz)
  estimator_gap_s: 0.25        # s; estimator steps missed this long (bus/IMU fault) reset its hidden state first
  device_lost_exit_s: 10.0     # s; motor bus or IMU gone this long (reopened meanwhile, wheels stopped): exit 1, systemd restarts

bridge:                        # goatd bridge: the ROS 2 graph (rmw_zenoh) and Foxglove (README, ROS 2 and Foxglove)
  distro: humble               # ROS 2 distribution of the graph: humble (no type hashes) or jazzy (RIHS01 hashes)
  domain_id: 0                 # ROS_DOMAIN_ID of the graph (the first field of every rmw_zenoh key)
  namespace: ''                # ROS namespace of the topics; '': from robot.id (goat-01 -> /goat_01)
  node: goatd_bridge           # ROS node name the bridge appears as
  ros_mode: peer               # the ROS graph's Zenoh session: peer or client (rmw_zenoh: peer)
  ros_connect: [tcp/localhost:7447]  # where it connects: rmw_zenoh's router (ros2 run rmw_zenoh_cpp rmw_zenohd)
  ros_listen: [tcp/127.0.0.1:0]  # where it listens for ROS peers (loopback, any port: peers on this machine)
  forward_cmd_vel: true        # forward the graph's cmd_vel (geometry_msgs/Twist) to cmd/vel
  foxglove_host: 127.0.0.1     # address of the Foxglove WebSocket server (0.0.0.0: every interface; no authentication)
  foxglove_port: 8765          # its port (0: any free one); null: no Foxglove server
