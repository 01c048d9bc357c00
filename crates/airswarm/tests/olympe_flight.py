"""Parrot's Olympe flies a simulated Anafi: connect, take off to a hover, moveBy, read state,
land. Each step prints one JSON line with what Olympe saw and the simulator's truth then.

Usage: olympe_flight.py DRONE_IP TRUTH_HOST:PORT
"""
import json
import logging
import socket
import sys
import time

import olympe
from olympe.messages.ardrone3.Piloting import Landing, TakeOff, moveBy
from olympe.messages.ardrone3.PilotingSettings import MaxTilt
from olympe.messages.ardrone3.PilotingSettingsState import MaxTiltChanged
from olympe.messages.ardrone3.SpeedSettings import MaxRotationSpeed, MaxVerticalSpeed
from olympe.messages.ardrone3.SpeedSettingsState import (
    MaxRotationSpeedChanged,
    MaxVerticalSpeedChanged,
)
from olympe.messages.ardrone3.PilotingEvent import moveByEnd
from olympe.messages.ardrone3.PilotingState import (
    AltitudeChanged,
    AttitudeChanged,
    FlyingStateChanged,
)
from olympe.messages.common.CommonState import BatteryStateChanged

olympe.log.update_config({"loggers": {"olympe": {"level": "WARNING"}, "ulog": {"level": "ERROR"}}})
logging.getLogger("olympe").setLevel(logging.WARNING)

ip, truth_at = sys.argv[1], sys.argv[2]
host, port = truth_at.rsplit(":", 1)


def truth():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.settimeout(2)
    s.sendto(b"?", (host, int(port)))
    all_ = json.loads(s.recv(1 << 20))
    return next(t for t in all_ if t["address"].startswith(ip + ":"))


def say(step, **kw):
    kw["step"] = step
    kw["truth"] = truth()
    print(json.dumps(kw), flush=True)


drone = olympe.Drone(ip)
t0 = time.time()
connected = drone.connect(retry=1)
say("connect", ok=bool(connected), seconds=time.time() - t0)
if not connected:
    sys.exit(1)

ok = drone(TakeOff() >> FlyingStateChanged(state="hovering", _timeout=15)).wait(20).success()
say("takeoff", ok=ok, state=str(drone.get_state(FlyingStateChanged)["state"]))

# Each setting waits for its ...Changed event with the new value (Olympe's own expectation).
ok = all(
    drone(cmd).wait(5).success()
    for cmd in (MaxTilt(25), MaxVerticalSpeed(1.5), MaxRotationSpeed(120))
)
say(
    "settings",
    ok=ok,
    max_tilt=drone.get_state(MaxTiltChanged)["current"],
    max_vertical=drone.get_state(MaxVerticalSpeedChanged)["current"],
    max_rotation=drone.get_state(MaxRotationSpeedChanged)["current"],
)

ok = drone(moveBy(1.0, 0.0, 0.0, 0.0) >> moveByEnd(_timeout=20)).wait(25).success()
end = drone.get_state(moveByEnd)
say("moveBy", ok=ok, dX=end["dX"], error=str(end["error"]))

att = drone.get_state(AttitudeChanged)
say(
    "state",
    ok=True,
    altitude=drone.get_state(AltitudeChanged)["altitude"],
    battery=drone.get_state(BatteryStateChanged)["percent"],
    yaw=att["yaw"],
)

ok = drone(Landing() >> FlyingStateChanged(state="landed", _timeout=15)).wait(20).success()
say("land", ok=ok, state=str(drone.get_state(FlyingStateChanged)["state"]))
drone.disconnect()
