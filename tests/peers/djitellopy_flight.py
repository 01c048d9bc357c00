"""DJITelloPy 2.5.0 flies the AirSwarm simulator: a peer nobody here wrote.

Run inside a network namespace whose drones live in another namespace (DJITelloPy binds
0.0.0.0:8889 and 0.0.0.0:8890 itself, so it cannot share a host with the drones).

    python djitellopy_flight.py single DRONE_IP TRUTH_IP:PORT
    python djitellopy_flight.py swarm  TRUTH_IP:PORT DRONE_IP...   (TRUTH "-": no truth checks)
    python djitellopy_flight.py video  DRONE_IP WIDTH HEIGHT       (the simulated camera, via PyAV)

Prints one JSON line per check and exits non-zero on the first failure.
"""
import json
import math
import socket
import sys

from djitellopy import Tello, TelloSwarm


def truth(addr):
    host, port = addr.rsplit(":", 1)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.settimeout(2.0)
    s.sendto(b"truth?", (host, int(port)))
    data, _ = s.recvfrom(65536)
    s.close()
    return json.loads(data)


def check(name, ok, **details):
    print(json.dumps({"check": name, "ok": bool(ok), **details}), flush=True)
    if not ok:
        sys.exit(1)


def near(a, b, tol=0.02):
    return abs(a - b) <= tol


def single(drone_ip, truth_addr):
    t = Tello(host=drone_ip)
    t.connect()
    check("connect", True)
    battery = t.get_battery()
    check("get_battery", 0 < battery <= 100, battery=battery)
    start = truth(truth_addr)[0]
    t.takeoff()
    p = truth(truth_addr)[0]
    check("takeoff", near(p["z_m"], 0.8) and p["flight"] == "Flying", z=p["z_m"])
    t.move_forward(50)
    p = truth(truth_addr)[0]
    check("move_forward(50)", near(p["x_m"] - start["x_m"], 0.5) and near(p["y_m"], start["y_m"]), x=p["x_m"])
    t.rotate_clockwise(90)
    p = truth(truth_addr)[0]
    check("rotate_clockwise(90)", near(math.degrees(p["yaw_rad"]), -90.0, 0.5), yaw_deg=math.degrees(p["yaw_rad"]))
    t.move_up(30)
    p = truth(truth_addr)[0]
    check("move_up(30)", near(p["z_m"], 1.1), z=p["z_m"])
    h = t.get_height()
    check("get_height", h == 110, height_cm=h)
    t.land()
    p = truth(truth_addr)[0]
    check("land", p["flight"] == "Landed" and near(p["z_m"], 0.0), z=p["z_m"])
    check("motions", p["motions"] == ["takeoff", "forward 50", "cw 90", "up 30", "land"], motions=p["motions"])


def swarm(truth_addr, ips):
    s = TelloSwarm.fromIps(ips)
    s.connect()
    check("swarm connect", True, drones=len(ips))
    if truth_addr == "-":
        # The drones' true poses are out of reach (behind bridges): the caller checks them.
        s.takeoff()
        check("swarm takeoff", True)
        s.move_forward(40)
        check("swarm move_forward(40)", True)
        s.land()
        check("swarm land", True)
        return
    start = truth(truth_addr)
    s.takeoff()
    now = truth(truth_addr)
    check("swarm takeoff", all(near(d["z_m"], 0.8) for d in now), z=[d["z_m"] for d in now])
    s.move_forward(40)
    now = truth(truth_addr)
    dx = [b["x_m"] - a["x_m"] for a, b in zip(start, now)]
    check("swarm move_forward(40)", all(near(x, 0.4) for x in dx), dx=dx)
    s.land()
    now = truth(truth_addr)
    check("swarm land", all(d["flight"] == "Landed" for d in now), flights=[d["flight"] for d in now])
    check("swarm motions once each", all(d["motions"] == ["takeoff", "forward 40", "land"] for d in now))


def video(drone_ip, width, height):
    import time

    t = Tello(host=drone_ip)
    t.connect()
    t.streamon()
    check("streamon", True)
    # DJITelloPy decodes udp://@0.0.0.0:11111 with PyAV in a background thread; its frame starts
    # as a black 400x300 placeholder.
    reader = t.get_frame_read()
    deadline = time.time() + 20
    frame = reader.frame
    while time.time() < deadline and frame.shape[:2] != (height, width):
        time.sleep(0.2)
        frame = reader.frame
    check("frame size", frame.shape == (height, width, 3), shape=list(frame.shape))
    check("frame content", float(frame.std()) > 15.0, std=round(float(frame.std()), 1))
    reader.stop()
    t.streamoff()
    check("streamoff", True)


if __name__ == "__main__":
    mode = sys.argv[1]
    if mode == "single":
        single(sys.argv[2], sys.argv[3])
    elif mode == "video":
        video(sys.argv[2], int(sys.argv[3]), int(sys.argv[4]))
    else:
        swarm(sys.argv[2], sys.argv[3:])
    print(json.dumps({"done": True}), flush=True)
