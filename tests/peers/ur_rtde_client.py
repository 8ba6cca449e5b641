"""A standard RTDE client library (ur_rtde, pip `ur-rtde`) against `truepose virtual-robot --ur`:
connect, set up its default output recipe, stream, and write input registers.
Prints one JSON line with what it saw. Usage: python3 ur_rtde_client.py HOST"""
import json
import sys
import time

import rtde_io
import rtde_receive

host = sys.argv[1]
r = rtde_receive.RTDEReceiveInterface(host, 500.0)
io = rtde_io.RTDEIOInterface(host, use_upper_range_registers=True)
io.setInputDoubleRegister(42, 0.625)
io.setInputIntRegister(42, 4242)
t0 = r.getTimestamp()
time.sleep(0.5)
out = {
    "connected": r.isConnected(),
    "q": r.getActualQ(),
    "tcp": r.getActualTCPPose(),
    "robot_mode": r.getRobotMode(),
    "safety_mode": r.getSafetyMode(),
    "runtime_state": r.getRuntimeState(),
    "elapsed": r.getTimestamp() - t0,
}
io.disconnect()
r.disconnect()
print(json.dumps(out))
