# tendon_drive on four CiA 402 servo drives (one per tendon) on socketcan can0.
# Bring the interface up first:  sudo ip link set can0 up type can bitrate 1000000
# Run:  python -m catheter_control.nodes.tendon_drive --ros-args --params-file config/canopen.yaml
/**:
  ros__parameters:
    backend: canopen            # or auto: CANopen if every node answers, sim (WARN) if none, refuse if some
    canopen:
      interface: socketcan
      channel: can0
      bitrate: 1000000          # [bit/s]; socketcan takes it from `ip link`
      node_ids: [1, 2, 3, 4]    # tendon_0..tendon_3
      eds: ""                   # "" = config/cia402.eds; give your drive's EDS/DCF
      spool_radius: 0.005       # [m]
      encoder_counts_per_rev: 4096   # [counts/motor rev], 0x6064 units
      gear_ratio: 4.0           # motor revs per spool rev
      rated_torque: 0.125       # [N m] motor rated torque, must equal 0x6076 (mN m)
      signs: [1, 1, 1, 1]       # -1 where positive counts pay the tendon out
      tension_source: actual_torque
      sync_rate: 1000.0         # [Hz] CSP cycle
      sync_source: periodic     # periodic | advance
      state_timeout: 0.5        # [s]
      sdo_timeout: 0.3          # [s]
      heartbeat_period: 0.05    # [s] written to 0x1017
      heartbeat_timeout: 0.25   # [s]
      pdo_timeout: 0.1          # [s]
      home_at_start: true
      master_node_id: 127       # the master's heartbeat 0x77F: configure each drive's consumer 0x1016 for it
      simulate_slaves: false
