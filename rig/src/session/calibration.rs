//! Cameras to and from their session messages (`camera_info`, `/tf_static`).

use super::msgs::{CameraInfo, Header, TransformStamped};
use ballrig_estimator::camera::{Camera, Distortion, Intrinsics};
use ballrig_estimator::physics::Mat3;
use ballrig_estimator::physics::Vec3;
use nalgebra::{Quaternion, Rotation3, UnitQuaternion};
use std::path::Path;

/// Camera index from `camera_<n>`.
pub fn camera_index(frame: &str) -> Option<u8> {
    frame.strip_prefix("camera_")?.parse().ok()
}

pub fn frame_name(id: u8) -> String {
    format!("camera_{id}")
}

/// Intrinsics from a CameraInfo; the error says what is wrong with it.
/// The largest distortion coefficient a calibration may have.
pub const DISTORTION_LIMIT: f64 = 1000.0;

/// How far from the world origin a camera may be, m (a court is 40 m long).
pub const CAMERA_RANGE_M: f64 = 10_000.0;

pub fn intrinsics_from(info: &CameraInfo) -> Result<Intrinsics, String> {
    let k = info.k;
    if !k.iter().all(|x| x.is_finite()) || k[0] <= 0.0 || k[4] <= 0.0 {
        return Err(format!("k = {k:?} is not a camera matrix (fx, fy > 0)"));
    }
    if info.width == 0 || info.height == 0 {
        return Err(format!("image size {}x{}", info.width, info.height));
    }
    // Finite is not enough: one camera with fx = 1e308 or a distortion of
    // 1e300 would pass and spoil every shot. The bounds are far outside
    // any lens (a field of view between 0.06 and 175 degrees, the
    // principal point within an image's width of the image, distortion
    // coefficients below 1000) and refuse only the absurd.
    let size = f64::from(info.width.max(info.height));
    let (w, h) = (f64::from(info.width), f64::from(info.height));
    for (name, f) in [("fx", k[0]), ("fy", k[4])] {
        if !(0.05 * size..=1000.0 * size).contains(&f) {
            return Err(format!(
                "{name} = {f:?} px for a {}x{} image: outside {:.0}..{:.0} px",
                info.width,
                info.height,
                0.05 * size,
                1000.0 * size
            ));
        }
    }
    if !(-w..=2.0 * w).contains(&k[2]) || !(-h..=2.0 * h).contains(&k[5]) {
        return Err(format!(
            "principal point ({:?}, {:?}) is more than an image away from the {}x{} image",
            k[2], k[5], info.width, info.height
        ));
    }
    let d = &info.d;
    if !d.iter().all(|x| x.is_finite()) {
        return Err("non-finite distortion coefficient".into());
    }
    if let Some(x) = d.iter().find(|x| x.abs() > DISTORTION_LIMIT) {
        return Err(format!(
            "distortion coefficient {x:?}: beyond +-{DISTORTION_LIMIT}"
        ));
    }
    let distortion = match (info.distortion_model.as_str(), d.len()) {
        (_, 0) => Distortion::None,
        ("plumb_bob", 5) => Distortion::PlumbBob([d[0], d[1], d[2], d[3], d[4]]),
        ("rational_polynomial", 8) => {
            Distortion::Rational([d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7]])
        }
        (m, n) => return Err(format!("distortion model `{m}` with {n} coefficients")),
    };
    Ok(Intrinsics {
        width: info.width,
        height: info.height,
        fx: k[0],
        fy: k[4],
        cx: k[2],
        cy: k[5],
        distortion,
    })
}

/// Pose from a `/tf_static` transform world -> camera_<n>.
pub fn pose_from(t: &TransformStamped) -> Result<(UnitQuaternion<f64>, Vec3), String> {
    let [x, y, z, w] = t.rotation;
    let q = Quaternion::new(w, x, y, z);
    let n = q.norm();
    if !n.is_finite() || (n - 1.0).abs() > 1e-3 {
        return Err(format!(
            "rotation {:?} is not a unit quaternion",
            t.rotation
        ));
    }
    let c = Vec3::from(t.translation);
    if !c.iter().all(|v| v.is_finite()) {
        return Err("non-finite translation".into());
    }
    if c.norm() > CAMERA_RANGE_M {
        return Err(format!(
            "translation {:?} is more than {CAMERA_RANGE_M} m from the world origin",
            t.translation
        ));
    }
    Ok((UnitQuaternion::from_quaternion(q), c))
}

pub fn camera_info_of(cam: &Camera, stamp_ns: i64) -> CameraInfo {
    let k = &cam.intrinsics;
    let (model, d) = match k.distortion {
        Distortion::None => ("plumb_bob", vec![0.0; 5]),
        Distortion::PlumbBob(d) => ("plumb_bob", d.to_vec()),
        Distortion::Rational(d) => ("rational_polynomial", d.to_vec()),
    };
    let kk = [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0];
    CameraInfo {
        header: Header::new(stamp_ns, frame_name(cam.id)),
        height: k.height,
        width: k.width,
        distortion_model: model.into(),
        d,
        k: kk,
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [
            k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
        ..Default::default()
    }
}

pub fn transform_of(cam: &Camera, stamp_ns: i64) -> TransformStamped {
    let q = cam.rotation.quaternion();
    TransformStamped {
        header: Header::new(stamp_ns, "world"),
        child_frame_id: frame_name(cam.id),
        translation: [cam.center.x, cam.center.y, cam.center.z],
        rotation: [q.i, q.j, q.k, q.w],
    }
}

/// A camera from its matrix K (row-major), distortion (5: plumb_bob, 8:
/// rational, else none), world_R_camera and centre.
pub fn camera_from(
    id: u8,
    width: u32,
    height: u32,
    k: &[f64],
    d: &[f64],
    world_r_cam: Mat3,
    center: Vec3,
) -> Camera {
    let distortion = match d.len() {
        5 => Distortion::PlumbBob([d[0], d[1], d[2], d[3], d[4]]),
        8 => Distortion::Rational([d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7]]),
        _ => Distortion::None,
    };
    Camera {
        id,
        intrinsics: Intrinsics {
            width,
            height,
            fx: k[0],
            fy: k[4],
            cx: k[2],
            cy: k[5],
            distortion,
        },
        // Bounded iterations: with 0, nalgebra loops until it converges.
        rotation: UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_eps(
            &world_r_cam,
            1e-12,
            100,
            Rotation3::identity(),
        )),
        center,
    }
}

/// Reads the calibration at the head of a session (everything before the
/// first detection).
pub fn read_cameras(path: &Path) -> Result<Vec<Camera>, super::reader::OpenError> {
    let mut r = super::SessionReader::open(path)?;
    while let Some(rec) = r.next() {
        if matches!(rec.payload, super::Payload::Detection { .. }) {
            break;
        }
    }
    let cams: Vec<Camera> = r.cameras().into_values().collect();
    if cams.is_empty() {
        return Err(super::reader::OpenError::NoCalibration {
            path: path.display().to_string(),
        });
    }
    Ok(cams)
}
