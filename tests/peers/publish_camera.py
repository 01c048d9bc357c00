"""A foreign ROS 2 camera driver: Cyclone DDS (the `cyclonedds` package from PyPI) publishing the
shared EuRoC micro as a stereo camera driver would: /cam0/image_raw and /cam1/image_raw (mono8,
sensor-data QoS), camera_info beside each, /imu0 (sensor_msgs/Imu at 200 Hz), and /tf_static
(reliable, transient local, as tf2 latches it: imu0 -> cam0, cam1 from each sensor.yaml's T_BS).
The pictures go out at their recorded rate (20 Hz), stamped with their recorded stamps.

Usage: publish_camera.py EUROC_DIR [--wait-s S] [--frames N]
It publishes once every topic has a subscriber (waiting at most S seconds), so how long
discovery takes on a loaded machine never loses pictures.
Prints one JSON line when done: pairs published."""
import argparse, json, os, time
import numpy as np
from PIL import Image as PilImage
from write_bag import euroc_sensor, quaternion
from ros2_types import *  # noqa: F401,F403

p = argparse.ArgumentParser()
p.add_argument("euroc")
p.add_argument("--wait-s", type=float, default=60.0)
p.add_argument("--frames", type=int)
args = p.parse_args()

cdr = Policy.DataRepresentation(use_cdrv0_representation=True)
sensor = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5), cdr)
latched = Qos(Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
              Policy.Durability.TransientLocal, Policy.History.KeepLast(1), cdr)
dp = DomainParticipant(0)
writer = lambda name, t, q: DataWriter(dp, Topic(dp, "rt" + name, t, qos=q), qos=q)
mav0 = os.path.join(args.euroc, "mav0")


def header(ns, frame):
    return Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id=frame)


cams = {}
for cam in ("cam0", "cam1"):
    t_bs, k, d, (w, h) = euroc_sensor(os.path.join(mav0, cam, "sensor.yaml"))
    rows = [l.split(",") for l in open(os.path.join(mav0, cam, "data.csv")) if not l.startswith("#")]
    files = [(int(r[0]), os.path.join(mav0, cam, "data", r[1].strip())) for r in rows]
    files = [f for f in files if os.path.isfile(f[1])][: args.frames]
    fx, fy, cx, cy = k
    info = lambda ns, cam=cam, w=w, h=h, fx=fx, fy=fy, cx=cx, cy=cy, d=d: CameraInfo(
        header=header(ns, cam), height=h, width=w, distortion_model="plumb_bob", d=list(d),
        k=[fx, 0, cx, 0, fy, cy, 0, 0, 1], r=[1, 0, 0, 0, 1, 0, 0, 0, 1],
        p=[fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0], binning_x=0, binning_y=0,
        roi=RegionOfInterest(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))
    # The pictures read before publishing, so the rate is the camera's, not the disk's.
    pixels = [(ns, np.asarray(PilImage.open(f).convert("L")).tobytes()) for ns, f in files]
    cams[cam] = dict(t_bs=t_bs, w=w, h=h, info=info, pixels=pixels,
                     image=writer(f"/{cam}/image_raw", Image, sensor),
                     camera_info=writer(f"/{cam}/camera_info", CameraInfo, sensor))
imu_rows = []
for line in open(os.path.join(mav0, "imu0", "data.csv")):
    if not line.startswith("#"):
        v = line.split(",")
        imu_rows.append((int(v[0]), [float(x) for x in v[1:7]]))
imu = writer("/imu0", Imu, sensor)
tf = writer("/tf_static", TFMessage, latched)


def transform(ns, child, m):
    x, y, z, w = quaternion(m[:3, :3])
    return TransformStamped(header=header(ns, "imu0"), child_frame_id=child, transform=Transform(
        translation=Vector3(x=m[0, 3], y=m[1, 3], z=m[2, 3]), rotation=Quaternion(x=x, y=y, z=z, w=w)))


first = cams["cam0"]["pixels"][0][0]
tf.write(TFMessage(transforms=[transform(first, c, cams[c]["t_bs"]) for c in ("cam0", "cam1")]))
writers = [c[k] for c in cams.values() for k in ("image", "camera_info")] + [imu, tf]
deadline = time.monotonic() + args.wait_s
while not all(w.get_matched_subscriptions() for w in writers):
    if time.monotonic() > deadline:
        raise SystemExit(f"no subscriber on every topic after {args.wait_s} s")
    time.sleep(0.05)
time.sleep(0.5)  # the subscriber's side of the match
start = time.monotonic()
published = 0
imu_at = 0
n = min(len(cams["cam0"]["pixels"]), len(cams["cam1"]["pixels"]))
for i in range(n):
    ns = cams["cam0"]["pixels"][i][0]
    due = start + (ns - first) * 1e-9
    # The IMU readings up to this picture, as the driver streams them.
    while imu_at < len(imu_rows) and imu_rows[imu_at][0] <= ns:
        t, v = imu_rows[imu_at]
        imu.write(Imu(header=header(t, "imu0"), orientation=Quaternion(x=0, y=0, z=0, w=1),
                      orientation_covariance=[-1.0] + [0.0] * 8,
                      angular_velocity=Vector3(x=v[0], y=v[1], z=v[2]), angular_velocity_covariance=[0.0] * 9,
                      linear_acceleration=Vector3(x=v[3], y=v[4], z=v[5]), linear_acceleration_covariance=[0.0] * 9))
        imu_at += 1
    time.sleep(max(0.0, due - time.monotonic()))
    for cam in ("cam0", "cam1"):
        c = cams[cam]
        stamp, px = c["pixels"][i]
        c["camera_info"].write(c["info"](stamp))
        c["image"].write(Image(header=header(stamp, cam), height=c["h"], width=c["w"], encoding="mono8",
                               is_bigendian=0, step=c["w"], data=px))
    published += 1
print(json.dumps({"pairs": published, "seconds": time.monotonic() - start}), flush=True)
time.sleep(0.5)
