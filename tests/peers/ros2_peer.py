"""A foreign ROS 2 participant: Cyclone DDS (the `cyclonedds` package from PyPI) with the ROS 2
message and service types of ros2_types.py (IDL structs under their ROS type names), services
framed as rmw_cyclonedds_cpp frames them (a client id and sequence number before the request).

Driven line by line on stdin; each command prints one JSON line:
  discover SECONDS        wait until every topic's writer and our cmd_vel/goal_pose readers match
  listen SECONDS          every topic of drone NAME: counts, last values, latencies
  call SERVICE            a std_srvs/Trigger service (e.g. /tello1/takeoff, /all/land)
  action CMD...           /NAME/tello_action, and the tello_response that follows
  drive VX SECONDS        cmd_vel at 20 Hz, then a zero twist
  goal X Y Z YAW_RAD      one goal_pose in the world frame
  quit
Usage: ros2_peer.py NAME"""
from ros2_types import *  # noqa: F401,F403 (the types, and what they import)

name = sys.argv[1]
cdr = Policy.DataRepresentation(use_cdrv0_representation=True)
# ROS 2's default QoS (reliable, keep last 10, volatile) and its sensor-data QoS, in plain CDR.
default = Qos(Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)), Policy.History.KeepLast(10), cdr)
sensor = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5), cdr)
dp = DomainParticipant(0)


def reader(topic, cls, qos=default):
    return DataReader(dp, Topic(dp, topic, cls, qos=qos), qos=qos)


def writer(topic, cls, qos=default):
    return DataWriter(dp, Topic(dp, topic, cls, qos=qos), qos=qos)


stamp_s = lambda h: h.stamp.sec + h.stamp.nanosec * 1e-9


def take_images(r, n):
    """sensor_msgs/Image samples parsed from their CDR bytes: the Python binding decodes a
    uint8[] element by element (seconds for 2 MB), which would be timed instead of the link."""
    out = []
    ret = ddspy_take(r._ref, SampleState.Any | ViewState.Any | InstanceState.Any, n)
    for data, info in ([] if isinstance(ret, int) else ret):
        if not info.valid_data:
            continue
        b, o = memoryview(data)[4:], 0  # after the encapsulation header
        def u32():
            nonlocal o
            o = (o + 3) & ~3
            v = struct.unpack_from("<I", b, o)[0]
            o += 4
            return v
        def string():
            nonlocal o
            n = u32()
            s = bytes(b[o:o + n - 1]).decode()
            o += n
            return s
        sec, nanosec = struct.unpack_from("<iI", b, 0)
        o = 8
        frame_id = string()
        height, width = u32(), u32()
        encoding = string()
        o += 1  # is_bigendian
        step = u32()
        size = u32()
        out.append({"stamp": sec + nanosec * 1e-9, "frame_id": frame_id, "height": height, "width": width,
                    "encoding": encoding, "step": step, "data": b[o:o + size]})
    return out
readers = {
    "pose": reader(f"rt/{name}/pose", PoseStamped),
    "odom": reader(f"rt/{name}/odom", Odometry),
    "tf": reader("rt/tf", TFMessage, Qos(Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.History.KeepLast(100), cdr)),
    "battery": reader(f"rt/{name}/battery", BatteryState),
    "flight_data": reader(f"rt/{name}/flight_data", FlightData),
    "link_status": reader(f"rt/{name}/link_status", DiagnosticStatus),
    "image_raw": reader(f"rt/{name}/image_raw", Image, sensor),
    "camera_info": reader(f"rt/{name}/camera_info", CameraInfo, sensor),
}
responses = reader(f"rt/{name}/tello_response", TelloResponse)
cmd_vel = writer(f"rt/{name}/cmd_vel", Twist)
goal_pose = writer(f"rt/{name}/goal_pose", PoseStamped)
client_id = random.getrandbits(63)
seq = 0
services = {}


def service(path, req_cls, resp_cls):
    if path not in services:
        ns = path.strip("/")
        w, r = writer(f"rq/{ns}Request", req_cls), reader(f"rr/{ns}Reply", resp_cls)
        # A request sent before discovery matched both ends would be lost (volatile QoS).
        end = time.time() + 15
        while time.time() < end and not (w.get_matched_subscriptions() and r.get_matched_publications()):
            time.sleep(0.05)
        services[path] = (w, r)
    return services[path]


def call(path, req_cls, resp_cls, timeout_s=30.0, **fields):
    global seq
    w, r = service(path, req_cls, resp_cls)
    seq += 1
    t0 = time.time()
    w.write(req_cls(client_id=client_id, seq=seq, **fields))
    while time.time() - t0 < timeout_s:
        for s in r.take(10):
            if type(s).__name__ == "InvalidSample":
                continue
            # Replies to other clients (or to our earlier calls) are not ours.
            if s.client_id == client_id and s.seq == seq:
                return s, (time.time() - t0) * 1e3
        time.sleep(0.005)
    return None, (time.time() - t0) * 1e3


def listen(seconds):
    out = {k: {"count": 0} for k in readers}
    lat = {"pose": [], "image_raw": []}
    end = time.time() + seconds
    while time.time() < end:
        for key, r in readers.items():
            for m in (take_images(r, 10) if key == "image_raw" else r.take(50)):
                now = time.time()
                if type(m).__name__ == "InvalidSample":  # a writer went away
                    continue
                o = out[key]
                o["count"] += 1
                if key == "pose":
                    lat["pose"].append((now - stamp_s(m.header)) * 1e3)
                    o.update(x=m.pose.position.x, y=m.pose.position.y, z=m.pose.position.z, qz=m.pose.orientation.z, qw=m.pose.orientation.w, frame_id=m.header.frame_id)
                elif key == "odom":
                    o.update(x=m.pose.pose.position.x, z=m.pose.pose.position.z, vx=m.twist.twist.linear.x, child=m.child_frame_id, frame_id=m.header.frame_id)
                elif key == "tf":
                    # /tf carries every drone's transform: keep this drone's.
                    for t in m.transforms:
                        if t.child_frame_id.startswith(name + "/"):
                            o.update(parent=t.header.frame_id, child=t.child_frame_id, x=t.transform.translation.x, z=t.transform.translation.z)
                elif key == "battery":
                    o.update(percentage=m.percentage, present=m.present, technology=m.power_supply_technology)
                elif key == "flight_data":
                    o.update(bat=m.bat, h=m.h, tof=m.tof, sdk=m.sdk, yaw=m.yaw, raw=m.raw)
                elif key == "link_status":
                    o.update(level=m.level, message=m.message, values={kv.key: kv.value for kv in m.values})
                elif key == "image_raw":
                    lat["image_raw"].append((now - m["stamp"]) * 1e3)
                    d = bytes(m["data"][::997])
                    o.update(width=m["width"], height=m["height"], encoding=m["encoding"], step=m["step"], bytes=len(m["data"]),
                             mean=sum(d) / len(d) if d else 0, stamp=m["stamp"], frame_id=m["frame_id"])
                elif key == "camera_info":
                    o.update(width=m.width, height=m.height, k=list(m.k), d=list(m.d), model=m.distortion_model, stamp=stamp_s(m.header))
        time.sleep(0.002)
    out["latency_ms"] = lat
    return out


for line in sys.stdin:
    w = line.split()
    if not w:
        continue
    if w[0] == "quit":
        break
    if w[0] == "discover":
        t0, end = time.time(), time.time() + float(w[1])
        def missing():
            m = [k for k, r in readers.items() if not r.get_matched_publications()]
            return m + [n for n, wr in (("cmd_vel", cmd_vel), ("goal_pose", goal_pose)) if not wr.get_matched_subscriptions()]
        while missing() and time.time() < end:
            time.sleep(0.05)
        result = {"missing": missing(), "s": time.time() - t0}
    elif w[0] == "listen":
        result = listen(float(w[1]))
    elif w[0] == "call":
        r, ms = call(w[1], Trigger_Request, Trigger_Response, structure_needs_at_least_one_member=0)
        result = {"answered": r is not None, "success": r.success if r else None, "message": r.message if r else None, "ms": ms}
    elif w[0] == "action":
        responses.take(100)
        r, ms = call(f"/{name}/tello_action", TelloAction_Request, TelloAction_Response, cmd=" ".join(w[1:]))
        answer = None
        end = time.time() + 2.0
        while answer is None and time.time() < end:
            for s in responses.take(10):
                if type(s).__name__ == "InvalidSample":
                    continue
                answer = {"rc": s.rc, "str": s.str}
            time.sleep(0.005)
        result = {"answered": r is not None, "rc": r.rc if r else None, "response": answer, "ms": ms}
    elif w[0] == "drive":
        vx, seconds = float(w[1]), float(w[2])
        end, sent = time.time() + seconds, 0
        while time.time() < end:
            cmd_vel.write(Twist(linear=Vector3(vx, 0.0, 0.0), angular=Vector3(0.0, 0.0, 0.0)))
            sent += 1
            time.sleep(0.05)
        cmd_vel.write(Twist(linear=Vector3(0.0, 0.0, 0.0), angular=Vector3(0.0, 0.0, 0.0)))
        result = {"sent": sent + 1}
    elif w[0] == "goal":
        x, y, z, yaw = map(float, w[1:5])
        t = time.time()
        h = Header(stamp=Time(sec=int(t), nanosec=int((t % 1) * 1e9)), frame_id="world")
        goal_pose.write(PoseStamped(header=h, pose=Pose(position=Vector3(x, y, z), orientation=Quaternion(0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)))))
        result = {"sent": 1}
    else:
        result = {"error": f"unknown command {w[0]}"}
    print(json.dumps(result), flush=True)
