# Parameters of gear_dynamics_node (node name: gear_dynamics), with their defaults.
#
#   install/gear_dynamics_ros/lib/gear_dynamics_ros/gear_dynamics_node \
#       --ros-args --params-file config/node_params.yaml
#
# Types are strict: write doubles with a decimal point (100.0, not 100), or the node
# refuses to start (exit status 2) saying which parameter has the wrong type.
# Parameters marked [restart] are read-only: they take effect at start only. All others
# can be set at run time (rcl_interfaces/srv/SetParameters on /gear_dynamics/set_parameters);
# a change to a model parameter rebuilds the model, and a change that cannot be used is
# refused with the reason while the model in service is kept.
gear_dynamics:
  ros__parameters:
    # ---- gear set -------------------------------------------------------------------
    gearset_file: ""                 # gear-set YAML; "" = built-in paper example
                                     # (config/sondkar_kahraman_2013.yaml)

    # ---- speed inputs [restart] -------------------------------------------------------
    sun_speed_topic: "sun_speed"     # std_msgs/Float64, "" disables
    ring_speed_topic: ""             # std_msgs/Float64, "" disables
    carrier_speed_topic: ""          # std_msgs/Float64, "" disables
    joint_state_topic: ""            # sensor_msgs/JointState (velocity field), "" disables
    speed_chunk_topic: ""            # gear_dynamics_msgs/SpeedChunk (stamped chunks, e.g. a 10 kHz
                                     # encoder; member, unit and rate in the message), "" disables
    array_topic: ""                  # std_msgs/Float64MultiArray | Float32MultiArray chunks, "" disables
    array_type: "float64"            # "float64" | "float32": the element type of array_topic
    array_member: "sun"              # "sun" | "ring" | "carrier": whose speed array_topic carries
    array_rate_hz: 10000.0           # [Hz] sample rate of array_topic
    array_units: "rpm"               # "rpm" | "rad/s" | "Hz": units of array_topic samples
    sun_joint: "sun_joint"           # joint names in the JointState ("" = not in it)
    ring_joint: "ring_joint"
    carrier_joint: "carrier_joint"
    speed_queue_depth: 5000          # messages that wait while the node is busy (5 s at 1 kHz);
                                     # the node takes all that wait in one go; beyond this they are
                                     # lost before the node, and counted (docs/ros.md)
    speed_batch_window_ms: 2.0       # [ms] a topic's messages are taken once the first has waited
                                     # this long, as one batch (less CPU per sample at 0.5-1 kHz,
                                     # at most this much more latency); 0 = each as it comes
    executor: "auto"                 # "auto" | "events" | "single_threaded": rclpy's EventsExecutor
                                     # (Jazzy, Kilted; a third of the per-message cost) or
                                     # SingleThreadedExecutor; auto = events where rclpy has it
    speed_qos_reliability: "reliable"  # "reliable" | "best_effort" (best_effort also hears
                                       # sensor-data publishers)

    # ---- vibration inputs [restart] (docs/ros.md, "Vibration inputs") -----------------
    vibration_channels: [""]         # one entry per channel: "topic,channel,unit,angle_deg,sample_rate_hz[,message_type]"
                                     # e.g. "ring_accel,ring_radial,m/s^2,0.0,20000.0"; message_type
                                     # vibration_chunk (default) | float32_array | float64_array;
                                     # [""] = none (ROS cannot type an empty list)
    vibration_period_s: 0.25         # [s] order tracking runs on a timer of this period
    order_cuts_rate_hz: 1.0          # [Hz] at most this many order_cuts per channel per second
    order_block_revolutions: 0.0     # revolutions per analysis block; 0 = 4 of the measured member
    order_overlap: 0.75              # [-] overlap of the blocks (0 to 0.95)
    order_window: "hann"             # hann | hamming | blackmanharris | flattop | boxcar

    # ---- speed checks (run time) ----------------------------------------------------------
    speed_units: "rpm"               # units of the Float64 topics: "rpm" | "rad/s" | "Hz"
    joint_state_units: "rad/s"       # units of JointState velocities (ROS convention: rad/s)
    speed_consistency_tolerance: 0.02  # [-] relative; Willis' relation when two non-held
                                       # members are measured
    stale_timeout_s: 1.0             # [s] no valid speed this long: diagnostics STALE; also
                                     # the age limit for combining two members' speeds
    reversible_members: ["sun", "ring", "carrier"]  # may run negative; a negative speed of
                                                    # any other member is rejected
    max_speed_rpm: 100000.0          # [rpm] absurd-speed limit: faster samples are rejected

    # ---- model (run time; a change rebuilds) -------------------------------------------------
    grid_min_hz: 100.0               # [Hz] published force spectra: lowest mesh frequency
    grid_max_hz: 0.0                 # [Hz] highest mesh frequency; 0 = auto: 1.1 x the highest
                                     # monitored critical mesh frequency (every resonance shown)
    grid_points: 2000                # linear grid points (2 to 20000)
    harmonics: 0                     # transmission-error harmonics: 0 = all in the file, else 1..L
    # stagger_rad: 0.0               # [rad] gamma_stg; default: the gear-set file's
                                     # transmission_error.stagger (uncomment to override)
    uncertainty_bands_file: ""       # p5..p95 bands of the natural frequencies (JSON of
                                     # gear-dynamics uncertainty --output): margins to the nearer
                                     # band edge; "" = none (margins to the nominal frequencies)
    damping_model: "file"            # "file" | "modal" (constant zeta) | "proportional" (C = eps K + eta M)
    # modal_damping_ratio: 0.02      # [-] zeta, for "modal" (default: the file's, else 0.02)
    # stiffness_damping_s: 1.35e-6   # [s] eps, for "proportional" (default: the file's, else 0)
    # mass_damping_per_s: 50.0       # [1/s] eta, for "proportional" (default: the file's, else 0)
    warn_margin_percent: 10.0        # [%] |margin| within this: WARN
    error_margin_percent: 3.0        # [%] |margin| within this: ERROR (0 < error <= warn <= 100)
    max_mode_frequency_hz: 20000.0   # [Hz] modes above this are not monitored

    # ---- outputs [restart] --------------------------------------------------------------
    output_dir: ""                   # "" = $ROS_HOME (or ~/.ros)/gear_dynamics/<YYYYmmdd-HHMMSS>;
                                     # summary.json is written there at shutdown
    mcap_enabled: true               # MCAP recording into output_dir (recorder layer
                                     # gear_dynamics_ros.recording.mcap_log, when installed)
    rerun_mode: "save"               # rerun stream (gear_dynamics_ros.viz.rerun_stream, when installed):
                                     # "save" (.rrd in output_dir) | "spawn" | "connect" | "off"
    rerun_url: ""                    # viewer URL for "connect" ("" = rerun's default)
    rerun_python: ""                 # the rerun worker's interpreter, a path ("" = the node's own
                                     # Python; Humble: a venv with its own rerun-sdk and numpy, README)
