"""Drives the virtual UR3 with SDU's ur_rtde, a standard RTDE client library (PyPI: ur-rtde).

Usage: python ur3_interop.py HOST   (the virtual UR3 listening on HOST:30004)
Prints one JSON line: the joints read, the rate the state timestamps advance at, the
robot and safety modes, after writing input_double_register_44 = 0.25 through RTDEIOInterface
(the test reads it back over RTDE).
"""
import json
import os
import sys
import time

import rtde_io
import rtde_receive

host = sys.argv[1]
variables = ["timestamp", "actual_q", "robot_mode", "safety_mode"]
r = rtde_receive.RTDEReceiveInterface(host, 125.0, variables, bool(os.environ.get("UR3_INTEROP_VERBOSE")))
io = rtde_io.RTDEIOInterface(host, False, True)
t0, s0 = time.time(), r.getTimestamp()
io.setInputDoubleRegister(44, 0.25)
time.sleep(0.5)
t1, s1 = time.time(), r.getTimestamp()
out = {
    "actual_q": list(r.getActualQ()),
    # State timestamps are controller seconds: 125 cycles of them per real second at real time.
    "rate_hz": 125.0 * (s1 - s0) / (t1 - t0) if t1 > t0 else 0.0,
    "robot_mode": r.getRobotMode(),
    "safety_mode": r.getSafetyMode(),
}
io.disconnect()
r.disconnect()
print(json.dumps(out))
