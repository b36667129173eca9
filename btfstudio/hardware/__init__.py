"""The gonioreflectometer: devices, kinematics, plans and the resumable capture engine (thesis 3.1-3.3).

Modules
-------
protocol    the line protocol of every device (framing, checksums, tags, replies, errors)
drivers     MotionController, Lamp, Camera over any pyserial URL, with retries and reconnects
testing     byte-dialogue testing of drivers (``expected_protocol``)
kinematics  (θl, φl, θv, φv) <-> device positions for a rig described in TOML (Bonn, CUReT, Yale)
plans       bonn81 / sparse / custom plans, ordered to minimise motion time, with their durations
capture     the session folder, the journal and the CaptureEngine (checkpoint per frame, faults, pause)
control     RigController: a Qt-free model for interactive use (the Capture panel)
sim         simulated devices on loopback sockets or ptys; a camera that renders raw DNG frames

Command line: ``btfstudio rig-sim``, ``btfstudio capture``, ``btfstudio info SESSION``,
``btfstudio bench capture``.
"""
