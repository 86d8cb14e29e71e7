//! ros2msg schema texts: the definitions ballrig writes, and a parser that
//! checks a file's schema against them.
//!
//! A schema is the main definition followed, for each dependency, by a line
//! of 80 `=`, `MSG: <type>` and its text (rosbag2's layout). Type names are
//! compared in the `pkg/Type` form, so `pkg/msg/Type`, `pkg/Type` and a bare
//! `Type` of the same package all match.

use std::collections::BTreeMap;

const SEPARATOR: &str =
    "================================================================================";

pub const TIME: &str = "int32 sec\nuint32 nanosec\n";
pub const HEADER: &str = "builtin_interfaces/Time stamp\nstring frame_id\n";
pub const POINT: &str = "float64 x\nfloat64 y\nfloat64 z\n";
pub const VECTOR3: &str = "float64 x\nfloat64 y\nfloat64 z\n";
pub const QUATERNION: &str = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n";
pub const TRANSFORM: &str =
    "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n";
pub const TRANSFORM_STAMPED: &str =
    "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n";
pub const TF_MESSAGE: &str = "geometry_msgs/TransformStamped[] transforms\n";
pub const ROI: &str =
    "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n";
pub const CAMERA_INFO: &str = "std_msgs/Header header\nuint32 height\nuint32 width\n\
string distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\n\
uint32 binning_x\nuint32 binning_y\nsensor_msgs/RegionOfInterest roi\n";
// The ballrig_msgs definitions live in the ROS 2 package that a workspace
// builds (ros/ballrig_msgs); the files written embed the same text.
pub const BALL_DETECTION: &str = include_str!("../../../ros/ballrig_msgs/msg/BallDetection.msg");
pub const POSE_KEYPOINTS: &str = include_str!("../../../ros/ballrig_msgs/msg/PoseKeypoints.msg");
pub const SHOT_EVENT: &str = include_str!("../../../ros/ballrig_msgs/msg/ShotEvent.msg");
pub const BALL_STATE: &str = include_str!("../../../ros/ballrig_msgs/msg/BallState.msg");
pub const BALL_BOUNCE: &str = include_str!("../../../ros/ballrig_msgs/msg/BallBounce.msg");
pub const SPIN_LABEL: &str = include_str!("../../../ros/ballrig_msgs/msg/SpinLabel.msg");
pub const LANDING_PREDICTION: &str =
    include_str!("../../../ros/ballrig_msgs/msg/LandingPrediction.msg");
pub const LANDING_ERROR: &str = include_str!("../../../ros/ballrig_msgs/msg/LandingError.msg");
/// What a tracker under test publishes over ROS 2 (`replay --dut-ros2`).
pub const LANDING_ANSWER: &str = include_str!("../../../ros/ballrig_msgs/msg/LandingAnswer.msg");
pub const DURATION: &str = "int32 sec\nuint32 nanosec\n";
pub const POSE: &str = "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n";
pub const COLOR_RGBA: &str = "float32 r\nfloat32 g\nfloat32 b\nfloat32 a\n";
/// visualization_msgs/Marker as ROS 2 Humble defines it (Jazzy has the
/// same fields and one more constant, ARROW_STRIP): a subscriber built
/// against either decodes what ballrig writes. Foxy's layout lacked the
/// texture, UV and mesh-file fields.
pub const MARKER: &str = "int32 ARROW=0\nint32 CUBE=1\nint32 SPHERE=2\nint32 CYLINDER=3\n\
int32 LINE_STRIP=4\nint32 LINE_LIST=5\nint32 CUBE_LIST=6\nint32 SPHERE_LIST=7\nint32 POINTS=8\n\
int32 TEXT_VIEW_FACING=9\nint32 MESH_RESOURCE=10\nint32 TRIANGLE_LIST=11\n\
int32 ADD=0\nint32 MODIFY=0\nint32 DELETE=2\nint32 DELETEALL=3\n\
std_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\ngeometry_msgs/Pose pose\n\
geometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\nbuiltin_interfaces/Duration lifetime\nbool frame_locked\n\
geometry_msgs/Point[] points\nstd_msgs/ColorRGBA[] colors\nstring texture_resource\n\
sensor_msgs/CompressedImage texture\nvisualization_msgs/UVCoordinate[] uv_coordinates\n\
string text\nstring mesh_resource\nvisualization_msgs/MeshFile mesh_file\n\
bool mesh_use_embedded_materials\n";
pub const COMPRESSED_IMAGE: &str = "std_msgs/Header header\nstring format\nuint8[] data\n";
pub const UV_COORDINATE: &str = "float32 u\nfloat32 v\n";
pub const MESH_FILE: &str = "string filename\nuint8[] data\n";
pub const MARKER_ARRAY: &str = "visualization_msgs/Marker[] markers\n";

/// The text of every type ballrig knows, by `pkg/Type`.
pub fn known(name: &str) -> Option<&'static str> {
    Some(match name {
        "builtin_interfaces/Time" => TIME,
        "std_msgs/Header" => HEADER,
        "geometry_msgs/Point" => POINT,
        "geometry_msgs/Vector3" => VECTOR3,
        "geometry_msgs/Quaternion" => QUATERNION,
        "geometry_msgs/Transform" => TRANSFORM,
        "geometry_msgs/TransformStamped" => TRANSFORM_STAMPED,
        "tf2_msgs/TFMessage" => TF_MESSAGE,
        "sensor_msgs/RegionOfInterest" => ROI,
        "sensor_msgs/CameraInfo" => CAMERA_INFO,
        "ballrig_msgs/BallDetection" => BALL_DETECTION,
        "ballrig_msgs/PoseKeypoints" => POSE_KEYPOINTS,
        "ballrig_msgs/ShotEvent" => SHOT_EVENT,
        "ballrig_msgs/BallState" => BALL_STATE,
        "ballrig_msgs/BallBounce" => BALL_BOUNCE,
        "ballrig_msgs/SpinLabel" => SPIN_LABEL,
        "ballrig_msgs/LandingPrediction" => LANDING_PREDICTION,
        "ballrig_msgs/LandingError" => LANDING_ERROR,
        "ballrig_msgs/LandingAnswer" => LANDING_ANSWER,
        "builtin_interfaces/Duration" => DURATION,
        "geometry_msgs/Pose" => POSE,
        "std_msgs/ColorRGBA" => COLOR_RGBA,
        "visualization_msgs/Marker" => MARKER,
        "visualization_msgs/MarkerArray" => MARKER_ARRAY,
        "sensor_msgs/CompressedImage" => COMPRESSED_IMAGE,
        "visualization_msgs/UVCoordinate" => UV_COORDINATE,
        "visualization_msgs/MeshFile" => MESH_FILE,
        _ => return None,
    })
}

/// `pkg/msg/Type` or `pkg/Type` to `pkg/Type`; a bare name is resolved in
/// `pkg` (and `Header` in `std_msgs`, as ROS 1 wrote it).
pub fn normalize(name: &str, pkg: &str) -> String {
    let parts: Vec<&str> = name.split('/').collect();
    match parts.as_slice() {
        [p, "msg", t] => format!("{p}/{t}"),
        [p, t] => format!("{p}/{t}"),
        ["Header"] => "std_msgs/Header".into(),
        [t] => format!("{pkg}/{t}"),
        _ => name.to_string(),
    }
}

const PRIMITIVES: &[&str] = &[
    "duration", "bool", "byte", "char", "int8", "uint8", "int16", "uint16", "int32", "uint32",
    "int64", "uint64", "float32", "float64", "string", "wstring",
];

/// A field: its type (normalised, with any array suffix) and name.
pub type Fields = Vec<(String, String)>;

fn parse_fields(text: &str, pkg: &str) -> Result<Fields, String> {
    let mut out = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let mut words = line.split_whitespace();
        let (Some(ty), Some(name)) = (words.next(), words.next()) else {
            return Err(format!("line {}: `{raw}` is not `type name`", i + 1));
        };
        if name.contains('=') || words.clone().next().is_some_and(|w| w.starts_with('=')) {
            continue; // a constant
        }
        let (base, suffix) = match ty.find('[') {
            Some(k) => (&ty[..k], &ty[k..]),
            None => (ty, ""),
        };
        let base = match base.split_once("<=") {
            Some((b, _)) => b, // bounded string
            None => base,
        };
        let base = if base == "time" {
            // ROS 1's builtin, which some tools still write into Header:
            // the same 8 bytes as builtin_interfaces/Time.
            "builtin_interfaces/Time".to_string()
        } else if PRIMITIVES.contains(&base) {
            base.to_string()
        } else {
            normalize(base, pkg)
        };
        out.push((format!("{base}{suffix}"), name.to_string()));
    }
    Ok(out)
}

/// A parsed schema: the fields of the main type and of each dependency.
#[derive(Debug)]
pub struct Schema {
    pub types: BTreeMap<String, Fields>,
}

/// Parses a ros2msg schema named `name` (any of the accepted spellings).
pub fn parse(name: &str, text: &str) -> Result<Schema, String> {
    let main = normalize(name, "");
    let pkg = main.split('/').next().unwrap_or("").to_string();
    let mut types = BTreeMap::new();
    let sep = format!("\n{SEPARATOR}\n");
    let mut sections = text.split(sep.as_str());
    let first = sections.next().unwrap_or("");
    types.insert(main.clone(), parse_fields(first, &pkg)?);
    for sec in sections {
        let (head, body) = sec.split_once('\n').unwrap_or((sec, ""));
        let Some(dep) = head.trim().strip_prefix("MSG:") else {
            return Err(format!(
                "dependency section starts `{head}`, expected `MSG: <type>`"
            ));
        };
        let dep = normalize(dep.trim(), "");
        let dep_pkg = dep.split('/').next().unwrap_or("").to_string();
        types.insert(dep.clone(), parse_fields(body, &dep_pkg)?);
    }
    // builtin_interfaces/Time needs no definition where `time` stood for it.
    types
        .entry("builtin_interfaces/Time".into())
        .or_insert_with(|| parse_fields(TIME, "builtin_interfaces").expect("own text"));
    // Every referenced type must be defined.
    for (ty, fields) in &types {
        for (fty, fname) in fields {
            let base = fty.split('[').next().unwrap_or(fty);
            if !PRIMITIVES.contains(&base) && !types.contains_key(base) {
                return Err(format!(
                    "{ty}.{fname}: type {base} is not defined in the schema"
                ));
            }
        }
    }
    Ok(Schema { types })
}

/// The full definition text (main + dependencies, depth first) that ballrig
/// writes for `pkg/Type`.
pub fn full_definition(name: &str) -> String {
    let main = normalize(name, "");
    let mut out = known(&main).expect("known type").to_string();
    let mut seen = vec![main.clone()];
    let mut stack = deps_of(&main);
    stack.reverse();
    while let Some(dep) = stack.pop() {
        if seen.contains(&dep) {
            continue;
        }
        seen.push(dep.clone());
        out.push_str(&format!(
            "{SEPARATOR}\nMSG: {dep}\n{}",
            known(&dep).expect("known")
        ));
        let mut more = deps_of(&dep);
        more.reverse();
        stack.extend(more);
    }
    out
}

fn deps_of(name: &str) -> Vec<String> {
    let pkg = name.split('/').next().unwrap_or("");
    parse_fields(known(name).expect("known"), pkg)
        .expect("own definitions parse")
        .into_iter()
        .map(|(t, _)| t.split('[').next().unwrap_or(&t).to_string())
        .filter(|t| !PRIMITIVES.contains(&t.as_str()))
        .collect()
}

/// Checks that a file's schema for `name` lays out the fields ballrig
/// decodes: same types, names and order for the type and every dependency.
pub fn check_compatible(name: &str, text: &str) -> Result<(), String> {
    let theirs = parse(name, text)?;
    let main = normalize(name, "");
    if known(&main).is_none() {
        return Err(format!("unknown type {main}"));
    }
    let ours = parse(&main, &full_definition(&main)).expect("own schema parses");
    for (ty, fields) in &ours.types {
        match theirs.types.get(ty) {
            None => return Err(format!("no definition of {ty}")),
            Some(f) if f != fields => {
                return Err(format!(
                    "{ty} has fields [{}], expected [{}]",
                    show(f),
                    show(fields)
                ))
            }
            _ => {}
        }
    }
    Ok(())
}

fn show(f: &Fields) -> String {
    f.iter()
        .map(|(t, n)| format!("{t} {n}"))
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn own_definitions_check_out_in_every_spelling() {
        for ty in [
            "ballrig_msgs/msg/BallDetection",
            "sensor_msgs/msg/CameraInfo",
            "tf2_msgs/msg/TFMessage",
        ] {
            let text = full_definition(ty);
            check_compatible(ty, &text).unwrap();
            let spelled = text.replace("MSG: std_msgs/Header", "MSG: std_msgs/msg/Header");
            check_compatible(ty, &spelled).unwrap();
        }
        assert!(full_definition("tf2_msgs/TFMessage").contains("MSG: geometry_msgs/Quaternion"));
    }

    #[test]
    fn a_changed_layout_or_missing_dependency_is_refused() {
        let ty = "ballrig_msgs/msg/BallDetection";
        let swapped = full_definition(ty).replace("float64 u\nfloat64 v", "float64 v\nfloat64 u");
        assert!(check_compatible(ty, &swapped)
            .unwrap_err()
            .contains("fields"));
        let cut = BALL_DETECTION.to_string();
        assert!(check_compatible(ty, &cut)
            .unwrap_err()
            .contains("not defined"));
    }
}
