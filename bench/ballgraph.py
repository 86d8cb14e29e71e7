"""The paper's ball graph in GTSAM, with the same factors and noise as
ballrig's factor graph (estimator/src/fg): used by bench/gtsam_compare.py and
tests/interop/test_gtsam_batch.py.

Projection: GTSAM's built-in GenericProjectionFactorCal3DS2 (Cal3DS2 is
OpenCV's plumb_bob with k3 = 0), Huber-robust, camera poses as variables
held by tight priors. Location, aerodynamic and bounce: CustomFactors with
analytic Jacobians, the formulas of ballrig's physics module.
"""
import math

import numpy as np
import gtsam
from gtsam.symbol_shorthand import L, V, W, X

HZ = 2.0 * math.pi


def skew(a):
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


class Model:
    def __init__(self, m):
        # This graph is the paper's: its bounce grips (ballrig's `--bounce grip`).
        if m.get("bounce", "grip") != "grip":
            raise ValueError(f"model bounce {m['bounce']!r}: this graph has only the grip bounce")
        self.__dict__.update(m)
        self.area = math.pi * self.radius ** 2
        self.c = 0.5 * self.rho * self.area / self.mass
        self.k = 1.5 * self.radius ** 2 / self.inner_radius ** 2
        self.contact_z = self.ground_z + self.radius

    def accel(self, v, w):
        """Acceleration and its Jacobians wrt v and w (in plain floats, then
        one array each: numpy's per-call overhead on 3-vectors was 97 % of
        this function's time, and it runs once per factor linearisation)."""
        vx, vy, vz = float(v[0]), float(v[1]), float(v[2])
        wx, wy, wz = float(w[0]), float(w[1]), float(w[2])
        s_ = math.sqrt(vx * vx + vy * vy + vz * vz)
        if s_ < 1e-9:
            return np.array([0.0, 0.0, -self.gravity]), np.zeros((3, 3)), np.zeros((3, 3))
        r, c, cd = self.radius, self.c, self.c_d
        wn = math.sqrt(wx * wx + wy * wy + wz * wz)
        h = 1.0 / (1.0 + 2.0 * r * wn / s_)
        dh = -2.0 * h * h
        ux, uy, uz = wy * vz - wz * vy, wz * vx - wx * vz, wx * vy - wy * vx  # w x v
        a = np.array([c * (-cd * s_ * vx + r * ux * h), c * (-cd * s_ * vy + r * uy * h),
                      -self.gravity + c * (-cd * s_ * vz + r * uz * h)])
        vv, uu, ww = (vx, vy, vz), (ux, uy, uz), (wx, wy, wz)
        # d|v|/dv = v/|v|; dS/dv = -(r |w| / |v|^3) v; dS/dw = (r / (|w| |v|)) w
        sv = -(r * wn / s_ ** 3)
        sw = r / (wn * s_) if wn > 0 else 0.0
        kw = ((0.0, -wz, wy), (wz, 0.0, -wx), (-wy, wx, 0.0))  # skew(w)
        kv = ((0.0, -vz, vy), (vz, 0.0, -vx), (-vy, vx, 0.0))  # skew(v)
        av = np.array([[c * (-cd * ((s_ if i == j else 0.0) + vv[i] * vv[j] / s_)
                             + r * (h * kw[i][j] + dh * uu[i] * sv * vv[j])) for j in range(3)] for i in range(3)])
        aw = np.array([[c * r * (-h * kv[i][j] + dh * uu[i] * sw * ww[j]) if wn > 0 else -c * r * kv[i][j]
                        for j in range(3)] for i in range(3)])
        return a, av, aw

    def acceleration(self, v, w):
        """The acceleration alone, in plain floats: the landing prediction
        and a tracker's carried states call it hundreds of times per
        detection, where numpy's per-call overhead is most of accel's time."""
        vx, vy, vz = float(v[0]), float(v[1]), float(v[2])
        wx, wy, wz = float(w[0]), float(w[1]), float(w[2])
        s_ = math.sqrt(vx * vx + vy * vy + vz * vz)
        if s_ < 1e-9:
            return np.array([0.0, 0.0, -self.gravity])
        r = self.radius
        h = 1.0 / (1.0 + 2.0 * r * math.sqrt(wx * wx + wy * wy + wz * wz) / s_)
        d, q = -self.c_d * s_, r * h
        c = self.c
        return np.array([
            c * (d * vx + q * (wy * vz - wz * vy)),
            c * (d * vy + q * (wz * vx - wx * vz)),
            -self.gravity + c * (d * vz + q * (wx * vy - wy * vx)),
        ])

    def bounce_mats(self):
        a = self.k / (1 + self.k)
        b = self.radius / (1 + self.k)
        dv_dv = np.diag([a, a, -self.e_z])
        dv_dw = np.array([[0, b, 0], [-b, 0, 0], [0, 0, 0.0]])
        roll = np.array([[0, -1 / self.radius, 0], [1 / self.radius, 0, 0], [0, 0, 0.0]])
        keep = np.diag([0, 0, 1.0])
        return dv_dv, dv_dw, roll @ dv_dv, roll @ dv_dw + keep

    def time_to_contact(self, l, v, dt):
        dz = l[2] - self.contact_z
        disc = v[2] ** 2 + 2 * self.gravity * dz
        t = (v[2] + math.sqrt(disc)) / self.gravity if disc > 0 else 0.0
        return min(max(t, 0.0), dt)

    def motion_sigmas(self, dt):
        dt = abs(dt)
        sl = max(0.5 * self.accel_sigma * dt * dt, self.min_sigma_l)
        sv = max(self.accel_sigma * dt, self.min_sigma_v)
        return np.array([sl, sl, sl, sv, sv, sv])


def hermite(p0, v0, p1, v1, h, s):
    s2, s3 = s * s, s * s * s
    p = (2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * h * v0 + (-2 * s3 + 3 * s2) * p1 + (s3 - s2) * h * v1
    v = ((6 * s2 - 6 * s) / h) * p0 + (3 * s2 - 4 * s + 1) * v0 + ((-6 * s2 + 6 * s) / h) * p1 + (3 * s2 - 2 * s) * v1
    return p, v


def predict_landings(m, p, v, w, t=0.0, dt=0.015, horizon=6.0):
    """Port of ballrig's predict_landings (estimator/src/physics/predict.rs):
    the next two landings from the state (p, v, w) at time t, each
    (x, y, z, t) or None."""
    out = []
    p = p.copy()
    p[2] = max(p[2], m.contact_z)
    dv_dv, dv_dw, dw_dv, dw_dw = m.bounce_mats()
    for _ in range(int(math.ceil(horizon / dt))):
        def a(v):
            return m.acceleration(v, w)
        a1 = a(v); v2 = v + a1 * dt / 2; a2 = a(v2); v3 = v + a2 * dt / 2; a3 = a(v3); v4 = v + a3 * dt; a4 = a(v4)
        p1 = p + (v + 2 * v2 + 2 * v3 + v4) * dt / 6
        v1 = v + (a1 + 2 * a2 + 2 * a3 + a4) * dt / 6
        if p1[2] <= m.contact_z and v1[2] < 0:
            lo, hi = 0.0, 1.0
            for _ in range(30):
                mid = 0.5 * (lo + hi)
                if hermite(p, v, p1, v1, dt, mid)[0][2] > m.contact_z:
                    lo = mid
                else:
                    hi = mid
            s = 0.5 * (lo + hi)
            pc, vc = hermite(p, v, p1, v1, dt, s)
            t = t + s * dt
            out.append((pc[0], pc[1], m.contact_z, t))
            if len(out) == 2:
                return out
            v, w = dv_dv @ vc + dv_dw @ w, dw_dv @ vc + dw_dw @ w
            pc[2] = m.contact_z
            p = pc
            continue
        p, v = p1, v1
        t += dt
    return out + [None] * (2 - len(out))


def predict(m, p, v, w):
    """The next two landings' (x, y) (or None), as bench/gtsam_compare.py scores them."""
    return [None if x is None else np.array(x[:2]) for x in predict_landings(m, p, v, w)]


def motion_factor(m, k0, k1, kw, dt):
    """Location and aerodynamic factors between states k0 and k1 (one segment)."""
    keys = [L(k0), V(k0), L(k1), V(k1), W(kw)]

    def err(this, values, H):
        l0, v0 = values.atPoint3(keys[0]), values.atPoint3(keys[1])
        l1, v1 = values.atPoint3(keys[2]), values.atPoint3(keys[3])
        w = values.atPoint3(keys[4])
        a, av, aw = m.accel(v0, w)
        h = 0.5 * dt * dt
        r = np.concatenate([l1 - (l0 + v0 * dt + a * h), v1 - (v0 + a * dt)])
        if H is not None:
            z = np.zeros((3, 3))
            I = np.eye(3)
            H[0] = np.vstack([-I, z])
            H[1] = np.vstack([-(I * dt + av * h), -(I + av * dt)])
            H[2] = np.vstack([I, z])
            H[3] = np.vstack([z, I])
            H[4] = np.vstack([-aw * h, -aw * dt])
        return r

    return gtsam.CustomFactor(gtsam.noiseModel.Diagonal.Sigmas(m.motion_sigmas(dt)), keys, err)


def bounce_factor(m, k0, k1, s, dt):
    keys = [L(k0), V(k0), W(s), L(k1), V(k1), W(s + 1)]
    dvv, dvw, dwv, dww = m.bounce_mats()

    def err(this, values, H):
        l0, v0, w0 = (values.atPoint3(k) for k in keys[:3])
        l1, v1, w1 = (values.atPoint3(k) for k in keys[3:])
        t1 = m.time_to_contact(l0, v0, dt)
        t2 = dt - t1
        r = np.concatenate([l1 - (l0 + v0 * t1 + v1 * t2), v1 - (dvv @ v0 + dvw @ w0), w1 - (dwv @ v0 + dww @ w0)])
        if H is not None:
            z = np.zeros((3, 3))
            I = np.eye(3)
            H[0] = np.vstack([-I, z, z])
            H[1] = np.vstack([-I * t1, -dvv, -dwv])
            H[2] = np.vstack([z, -dvw, -dww])
            H[3] = np.vstack([I, z, z])
            H[4] = np.vstack([-I * t2, I, z])
            H[5] = np.vstack([z, z, I])
        return r

    sig = np.array([m.bounce_sigma_l] * 3 + [m.bounce_sigma_v] * 3 + [m.bounce_sigma_w] * 3)
    return gtsam.CustomFactor(gtsam.noiseModel.Diagonal.Sigmas(sig), keys, err)


def camera_pose(cam):
    R = np.array(cam["world_R_camera"]).reshape(3, 3)
    return gtsam.Pose3(gtsam.Rot3(R), np.array(cam["center"]))


def calibration(cam):
    """GTSAM's calibration of a camera: Cal3DS2 (k1 k2 p1 p2) where the
    camera's k3 is 0; where it is not (Cal3DS2 has no k3), a pinhole
    Cal3_S2, the detections then undistorted first (`undistort`)."""
    d = cam["distortion"]
    assert len(d) == 5, "plumb_bob (k1 k2 p1 p2 k3) only"
    if abs(d[4]) < 1e-15:
        return gtsam.Cal3DS2(cam["fx"], cam["fy"], 0.0, cam["cx"], cam["cy"], d[0], d[1], d[2], d[3])
    return gtsam.Cal3_S2(cam["fx"], cam["fy"], 0.0, cam["cx"], cam["cy"])


def undistort(cam, u, v):
    """The pixel a pinhole camera would have seen: the plumb_bob model
    (k1 k2 p1 p2 k3, OpenCV's) inverted by Newton's method."""
    k1, k2, p1, p2, k3 = cam["distortion"]
    fx, fy, cx, cy = cam["fx"], cam["fy"], cam["cx"], cam["cy"]
    xd, yd = (u - cx) / fx, (v - cy) / fy

    def dist(x, y):
        r2 = x * x + y * y
        rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        return (x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y)

    x, y, h = xd, yd, 1e-7
    for _ in range(30):
        dx, dy = dist(x, y)
        ax, ay = dist(x + h, y)
        bx, by = dist(x, y + h)
        j = np.array([[(ax - dx) / h, (bx - dx) / h], [(ay - dy) / h, (by - dy) / h]])
        step = np.linalg.solve(j, np.array([dx - xd, dy - yd]))
        x, y = x - step[0], y - step[1]
    return fx * x + cx, fy * y + cy


def projection_factor(m, cam, cal, u, v, k):
    base = gtsam.noiseModel.Isotropic.Sigma(2, m.pixel_sigma)
    noise = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(m.huber), base)
    if isinstance(cal, gtsam.Cal3_S2):
        return gtsam.GenericProjectionFactorCal3_S2(np.array(undistort(cam, u, v)), noise, X(cam["id"]), L(k), cal)
    return gtsam.GenericProjectionFactorCal3DS2(np.array([u, v]), noise, X(cam["id"]), L(k), cal)


def add_cameras(graph, values, cams, rotation_rad=1e-6, center_m=1e-6):
    """Camera pose variables, each held by a prior on its calibration (by
    default tight, 1 urad and 1 um: ballrig's online tracker holds them
    fixed)."""
    cals = {}
    sigmas = np.array([rotation_rad] * 3 + [center_m] * 3)
    for c in cams:
        pose = camera_pose(c)
        graph.add(gtsam.PriorFactorPose3(X(c["id"]), pose, gtsam.noiseModel.Diagonal.Sigmas(sigmas)))
        values.insert(X(c["id"]), pose)
        cals[c["id"]] = calibration(c)
    return cals


def batch_graph(model, cams, track, pose_priors=None):
    """The whole-track graph of ballrig's batch smoother, and its initial
    values; with pose_priors (rotation_rad, center_m) the camera poses are
    variables under those priors."""
    m = Model(model)
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    by_id = {c["id"]: c for c in cams}
    cals = add_cameras(graph, values, cams, *(pose_priors or (1e-6, 1e-6)))
    nodes = track["nodes"]
    for k, n in enumerate(nodes):
        x = np.array(n["x"])
        values.insert(L(k), x[:3])
        values.insert(V(k), x[3:])
        graph.add(projection_factor(m, by_id[n["cam"]], cals[n["cam"]], n["u"], n["v"], k))
        if k + 1 < len(nodes):
            n1 = nodes[k + 1]
            dt = n1["t"] - n["t"]
            if n1["seg"] > n["seg"]:
                graph.add(bounce_factor(m, k, k + 1, n["seg"], max(dt, 0.0)))
            else:
                graph.add(motion_factor(m, k, k + 1, n["seg"], dt))
    last_seg = nodes[-1]["seg"]
    for s in range(last_seg + 1):
        values.insert(W(s), np.array(track["spins"][s]))
    x0 = np.array(nodes[0]["x"])
    graph.add(gtsam.PriorFactorPoint3(L(0), x0[:3], gtsam.noiseModel.Isotropic.Sigma(3, track["first_sigma_l"])))
    graph.add(gtsam.PriorFactorPoint3(V(0), x0[3:], gtsam.noiseModel.Isotropic.Sigma(3, track["first_sigma_v"])))
    graph.add(gtsam.PriorFactorPoint3(W(0), np.array(track["spin_mean"]), gtsam.noiseModel.Isotropic.Sigma(3, track["spin_sigma"])))
    return graph, values, m
