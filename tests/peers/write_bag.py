"""Writes a shared dataset as a ROS 2 bag with the `rosbags` library (a writer nobody here wrote),
laid out as the drivers publish: sensor_msgs/Image with camera_info beside each picture topic,
sensor_msgs/Imu, and /tf_static for the extrinsics.

  euroc: EuRoC micro as its ROS bags name it (/cam0/image_raw, /cam1/image_raw mono8, raw and
         distorted, camera_info with K and D and P = [K|0]; /imu0; /tf_static imu0 -> cam0, cam1
         from each sensor.yaml's T_BS)
  tum:   TUM teddy as realsense-ros 4.x names an RGB-D camera (/camera/camera/color/image_raw rgb8,
         /camera/camera/aligned_depth_to_color/image_raw 16UC1 millimetres)

Usage: write_bag.py euroc|tum DATASET_DIR OUT (mcap|sqlite3) [--frames N] [--no-camera-info]
       [--encoding ENC] [--depth-half] [--empty] [--chunks zstd|lz4] [--compressed]

--compressed (tum) publishes as image_transport's plugins do: colour on .../image_raw/compressed
(JPEG, format "rgb8; jpeg compressed bgr8"), depth on .../image_raw/compressedDepth (format
"16UC1; compressedDepth png": a 12-byte header, then a 16-bit PNG of millimetres).
--chunks rewrites the MCAP with Foxglove's `mcap` writer and its chunks compressed so, as
rosbag2's MCAP plugin writes by default (zstd).
"""
import argparse, io, os, struct
import numpy as np
from PIL import Image as PilImage
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

ts = get_typestore(Stores.ROS2_HUMBLE)
T = ts.types
Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]


def header(ns, frame):
    return Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id=frame)


def image(ns, frame, pixels, encoding):
    h, w = pixels.shape[:2]
    data = np.ascontiguousarray(pixels).view(np.uint8).reshape(-1)
    return T["sensor_msgs/msg/Image"](header=header(ns, frame), height=h, width=w, encoding=encoding,
                                       is_bigendian=0, step=data.size // h, data=data)


def camera_info(ns, frame, w, h, k, d):
    fx, fy, cx, cy = k
    K = np.array([fx, 0, cx, 0, fy, cy, 0, 0, 1], dtype=np.float64)
    P = np.array([fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0], dtype=np.float64)
    roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    return T["sensor_msgs/msg/CameraInfo"](header=header(ns, frame), height=h, width=w,
                                            distortion_model="plumb_bob", d=np.array(d, dtype=np.float64),
                                            k=K, r=np.eye(3).reshape(-1), p=P, binning_x=0, binning_y=0, roi=roi)


def quaternion(r):
    # A rotation matrix as (x, y, z, w).
    w = np.sqrt(max(0.0, 1 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    x = np.copysign(np.sqrt(max(0.0, 1 + r[0, 0] - r[1, 1] - r[2, 2])) / 2, r[2, 1] - r[1, 2])
    y = np.copysign(np.sqrt(max(0.0, 1 - r[0, 0] + r[1, 1] - r[2, 2])) / 2, r[0, 2] - r[2, 0])
    z = np.copysign(np.sqrt(max(0.0, 1 - r[0, 0] - r[1, 1] + r[2, 2])) / 2, r[1, 0] - r[0, 1])
    return x, y, z, w


def transform(ns, parent, child, m):
    x, y, z, w = quaternion(m[:3, :3])
    V, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    return T["geometry_msgs/msg/TransformStamped"](
        header=header(ns, parent), child_frame_id=child,
        transform=T["geometry_msgs/msg/Transform"](translation=V(x=m[0, 3], y=m[1, 3], z=m[2, 3]),
                                                   rotation=Q(x=x, y=y, z=z, w=w)))


def euroc_sensor(path):
    text = open(path).read()
    data = text.split("data:")[1].split("]")[0].strip(" [\n")
    t_bs = np.array([float(v) for v in data.replace("\n", " ").split(",")]).reshape(4, 4)
    get = lambda key: [float(v) for v in text.split(key + ":")[1].split("]")[0].strip(" [").split(",")]
    return t_bs, get("intrinsics"), get("distortion_coefficients"), [int(v) for v in get("resolution")]


def euroc(src, args, put):
    mav0 = os.path.join(src, "mav0")
    cams = {}
    for cam in ("cam0", "cam1"):
        t_bs, k, d, (w, h) = euroc_sensor(os.path.join(mav0, cam, "sensor.yaml"))
        rows = [l.split(",") for l in open(os.path.join(mav0, cam, "data.csv")) if not l.startswith("#")]
        files = [(int(r[0]), os.path.join(mav0, cam, "data", r[1].strip())) for r in rows]
        cams[cam] = (t_bs, k, d, w, h, [f for f in files if os.path.isfile(f[1])])
    msgs = []
    first = cams["cam0"][5][0][0]
    tf = [transform(first, "imu0", cam, cams[cam][0]) for cam in ("cam0", "cam1")]
    msgs.append((first, "/tf_static", "tf2_msgs/msg/TFMessage", T["tf2_msgs/msg/TFMessage"](transforms=tf)))
    for cam in ("cam0", "cam1"):
        t_bs, k, d, w, h, files = cams[cam]
        for ns, f in files[: args.frames]:
            px = np.asarray(PilImage.open(f).convert("L"))
            msgs.append((ns, f"/{cam}/image_raw", "sensor_msgs/msg/Image", image(ns, cam, px, args.encoding or "mono8")))
            if not args.no_camera_info:
                msgs.append((ns, f"/{cam}/camera_info", "sensor_msgs/msg/CameraInfo", camera_info(ns, cam, w, h, k, d)))
    V, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    for line in open(os.path.join(mav0, "imu0", "data.csv")):
        if line.startswith("#"):
            continue
        v = [float(x) for x in line.split(",")]
        ns = int(line.split(",")[0])
        m = T["sensor_msgs/msg/Imu"](header=header(ns, "imu0"), orientation=Q(x=0, y=0, z=0, w=1),
                                      orientation_covariance=np.array([-1.0] + [0.0] * 8),
                                      angular_velocity=V(x=v[1], y=v[2], z=v[3]), angular_velocity_covariance=np.zeros(9),
                                      linear_acceleration=V(x=v[4], y=v[5], z=v[6]), linear_acceleration_covariance=np.zeros(9))
        msgs.append((ns, "/imu0", "sensor_msgs/msg/Imu", m))
    return msgs


def tum(src, args, put):
    def listing(name):
        out = []
        for l in open(os.path.join(src, name)):
            if l.startswith("#") or not l.strip():
                continue
            t, f = l.split()[:2]
            p = os.path.join(src, f)
            if os.path.isfile(p):
                out.append((int(round(float(t) * 1e9)), p))
        return out
    cam = open(os.path.join(src, "camera.yaml")).read()
    k = [float(v) for v in cam.split("camera_matrix:")[1].split("[")[1].split("]")[0].split(",")]
    kk = (k[0], k[4], k[2], k[5])
    ns0 = "/camera/camera"
    msgs = []
    for ns, f in listing("rgb.txt")[: args.frames]:
        px = np.asarray(PilImage.open(f).convert("RGB"))
        enc = args.encoding or "rgb8"
        if args.compressed:
            buf = io.BytesIO()
            PilImage.fromarray(px).save(buf, format="JPEG", quality=95)
            m = T["sensor_msgs/msg/CompressedImage"](header=header(ns, "camera_color_optical_frame"),
                                                     format="rgb8; jpeg compressed bgr8",
                                                     data=np.frombuffer(buf.getvalue(), dtype=np.uint8))
            msgs.append((ns, f"{ns0}/color/image_raw/compressed", "sensor_msgs/msg/CompressedImage", m))
        else:
            msgs.append((ns, f"{ns0}/color/image_raw", "sensor_msgs/msg/Image", image(ns, "camera_color_optical_frame", px, enc)))
        if not args.no_camera_info:
            msgs.append((ns, f"{ns0}/color/camera_info", "sensor_msgs/msg/CameraInfo",
                         camera_info(ns, "camera_color_optical_frame", px.shape[1], px.shape[0], kk, [0.0] * 5)))
    for ns, f in listing("depth.txt")[: args.frames]:
        raw = np.asarray(PilImage.open(f)).astype(np.uint32)
        mm = ((raw + 2) // 5).astype(np.uint16)  # TUM's 1/5000 m to REP 118's millimetres
        if args.depth_half:
            mm = mm[::2, ::2]
        if args.compressed:
            buf = io.BytesIO()
            PilImage.fromarray(mm.astype(np.uint16)).save(buf, format="PNG")
            # compressed_depth_image_transport's ConfigHeader: format (0: INV_DEPTH), two floats.
            data = struct.pack("<iff", 0, 0.0, 0.0) + buf.getvalue()
            m = T["sensor_msgs/msg/CompressedImage"](header=header(ns, "camera_color_optical_frame"),
                                                     format="16UC1; compressedDepth png",
                                                     data=np.frombuffer(data, dtype=np.uint8))
            msgs.append((ns, f"{ns0}/aligned_depth_to_color/image_raw/compressedDepth",
                         "sensor_msgs/msg/CompressedImage", m))
        else:
            msgs.append((ns, f"{ns0}/aligned_depth_to_color/image_raw", "sensor_msgs/msg/Image",
                         image(ns, "camera_color_optical_frame", mm, "16UC1")))
    return msgs


def main():
    p = argparse.ArgumentParser()
    p.add_argument("kind", choices=["euroc", "tum"])
    p.add_argument("src")
    p.add_argument("out")
    p.add_argument("storage", choices=["mcap", "sqlite3"])
    p.add_argument("--frames", type=int)
    p.add_argument("--no-camera-info", action="store_true")
    p.add_argument("--encoding")
    p.add_argument("--depth-half", action="store_true")
    p.add_argument("--empty", action="store_true")
    p.add_argument("--chunks", choices=["zstd", "lz4"])
    p.add_argument("--compressed", action="store_true")
    args = p.parse_args()
    plugin = StoragePlugin.MCAP if args.storage == "mcap" else StoragePlugin.SQLITE3
    msgs = [] if args.empty else (euroc if args.kind == "euroc" else tum)(args.src, args, None)
    msgs.sort(key=lambda m: m[0])
    with Writer(args.out, version=9, storage_plugin=plugin) as w:
        conns = {}
        if args.empty:
            conns["/camera/camera/color/image_raw"] = w.add_connection(
                "/camera/camera/color/image_raw", "sensor_msgs/msg/Image", typestore=ts)
        for ns, topic, kind, msg in msgs:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, kind, typestore=ts)
            w.write(conns[topic], ns, ts.serialize_cdr(msg, kind))
    if args.chunks:
        name = os.path.basename(os.path.normpath(args.out))
        recompress(os.path.join(args.out, name + ".mcap"), args.chunks)




def recompress(path, kind):
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer as McapWriter
    tmp = path + ".tmp"
    with open(path, "rb") as src, open(tmp, "wb") as dst:
        reader = make_reader(src)
        w = McapWriter(dst, compression=CompressionType.ZSTD if kind == "zstd" else CompressionType.LZ4)
        w.start(profile="ros2", library="mcap-python")
        schemas, channels = {}, {}
        for schema, channel, message in reader.iter_messages():
            if schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = w.register_channel(channel.topic, channel.message_encoding,
                                                          schemas[schema.id], channel.metadata)
            w.add_message(channels[channel.id], message.log_time, message.data, message.publish_time)
        w.finish()
    os.replace(tmp, path)


if __name__ == "__main__":
    main()
