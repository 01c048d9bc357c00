"""A plain monocular visual odometry in OpenCV, the peer `slam --tello` is measured beside.

The textbook pipeline (as the Tello monocular VO that recorded the shared flight, and most
tutorials, do it): ORB features; the map started from the essential matrix between a first
view and the first later frame with enough parallax (cv2.findEssentialMat, cv2.recoverPose);
every later frame placed by PnP with RANSAC on the triangulated points (cv2.solvePnPRansac),
and new points triangulated between it and the last keyframe. No bundle adjustment, no loop
closure, no relocalization: a frame PnP cannot place is dropped.

usage: opencv_mono_vo.py FOLDER OUT.tum   (FOLDER: images/, state.csv with Image and Time, calib.txt)
Writes the camera centres in the first camera's frame (units of the first baseline).
"""

import csv
import os
import sys

import cv2
import numpy as np


LOCAL_POINTS = 2000


def main(folder, out):
    with open(os.path.join(folder, "calib.txt")) as f:
        p = [float(x) for x in f.readline().split()]
    K = np.array([[p[0], 0, p[2]], [0, p[5], p[6]], [0, 0, 1]])
    frames = []
    with open(os.path.join(folder, "state.csv")) as f:
        for row in csv.DictReader(f):
            stem = row["Image"].strip().lstrip("/")
            for ext in ("jpg", "png"):
                path = os.path.join(folder, "images", f"{stem}.{ext}")
                if os.path.exists(path):
                    frames.append((float(row["Time"]), path))
                    break
    orb = cv2.ORB_create(1200)
    bf = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True)

    def features(path):
        img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
        kp, des = orb.detectAndCompute(img, None)
        return np.float32([k.pt for k in kp]), des

    poses = []  # (t, R_cw, t_cw)
    first = None
    points = None  # 3D points (world) and their descriptors
    key = None  # last keyframe: (pts, des, R, t)
    for t, path in frames:
        pts, des = features(path)
        if des is None or len(pts) < 50:
            continue
        if points is None:
            if first is None:
                first = (t, pts, des)
                continue
            m = bf.match(first[2], des)
            if len(m) < 100:
                first = (t, pts, des)
                continue
            p1 = first[1][[x.queryIdx for x in m]]
            p2 = pts[[x.trainIdx for x in m]]
            try:
                E, mask = cv2.findEssentialMat(p1, p2, K, cv2.RANSAC, 0.999, 1.0)
            except cv2.error:
                # No motion at all between the two (the drone on the ground): no model.
                continue
            if E is None or E.shape != (3, 3):
                continue
            n, R, tr, mask = cv2.recoverPose(E, p1, p2, K, mask=mask)
            # Enough parallax: the median flow of the inliers over 20 pixels.
            good = mask.ravel() > 0
            if n < 100 or np.median(np.linalg.norm(p2[good] - p1[good], axis=1)) < 20:
                continue
            P1 = K @ np.hstack([np.eye(3), np.zeros((3, 1))])
            P2 = K @ np.hstack([R, tr])
            X = cv2.triangulatePoints(P1, P2, p1[good].T, p2[good].T)
            X = (X[:3] / X[3]).T
            ok = X[:, 2] > 0
            points = (X[ok], des[[x.trainIdx for x in m]][good][ok])
            poses.append((first[0], np.eye(3), np.zeros(3)))
            poses.append((t, R, tr.ravel()))
            key = (pts, des, R, tr.ravel())
            continue
        m = bf.match(points[1], des)
        if len(m) < 15:
            continue
        obj = points[0][[x.queryIdx for x in m]]
        img = pts[[x.trainIdx for x in m]]
        ok, rvec, tvec, inl = cv2.solvePnPRansac(obj, img, K, None, reprojectionError=3.0)
        if not ok or inl is None or len(inl) < 15:
            continue
        R, _ = cv2.Rodrigues(rvec)
        tv = tvec.ravel()
        poses.append((t, R, tv))
        # A new keyframe when under half the map's points matched: triangulate against the last.
        if len(inl) < 0.5 * len(points[0]) or len(inl) < 150:
            km = bf.match(key[1], des)
            if len(km) >= 30:
                q1 = key[0][[x.queryIdx for x in km]]
                q2 = pts[[x.trainIdx for x in km]]
                P1 = K @ np.hstack([key[2], key[3].reshape(3, 1)])
                P2 = K @ np.hstack([R, tv.reshape(3, 1)])
                X = cv2.triangulatePoints(P1, P2, q1.T, q2.T)
                X = (X[:3] / X[3]).T
                depth1 = (key[2] @ X.T).T + key[3]
                depth2 = (R @ X.T).T + tv
                # In front of both, and seen at a degree of parallax or more.
                c1 = -key[2].T @ key[3]
                c2 = -R.T @ tv
                r1 = X - c1
                r2 = X - c2
                cos = np.sum(r1 * r2, axis=1) / (
                    np.linalg.norm(r1, axis=1) * np.linalg.norm(r2, axis=1) + 1e-12
                )
                keep = (depth1[:, 2] > 0) & (depth2[:, 2] > 0) & (cos < np.cos(np.radians(1.0)))
                # A local map: the newest points only, as a VO keeps.
                points = (
                    np.vstack([points[0], X[keep]])[-LOCAL_POINTS:],
                    np.vstack([points[1], des[[x.trainIdx for x in km]][keep]])[-LOCAL_POINTS:],
                )
            key = (pts, des, R, tv)
    with open(out, "w") as f:
        for t, R, tv in poses:
            c = -R.T @ tv
            f.write(f"{t:.6f} {c[0]:.6f} {c[1]:.6f} {c[2]:.6f} 0 0 0 1\n")
    print(f"{len(poses)} of {len(frames)} frames placed")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
