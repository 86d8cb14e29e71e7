//! AlphaPose's result file, as its demo writes it (`--format` default):
//! a JSON list of people, one entry per person per image:
//! `{"image_id": "123.jpg", "category_id": 1, "keypoints": [x, y, c, ...],
//! "score": 2.7, "box": [x, y, w, h], "idx": 3}`. `keypoints` holds 26
//! triples (`halpe26`) or 17 (`coco17`); `idx` is the track id when
//! AlphaPose tracked (`--pose_track`), and may be missing, a number or a
//! one-element list.
//!
//! Frame times come from a separate file, since AlphaPose knows only image
//! names: lines `image_id,time_s` (a header line is allowed), or one time
//! per line for images named by their frame number (`0.jpg`, `000001.png`:
//! line k is frame k).

use super::msgs::{Header, PoseKeypoints};
use ballrig_estimator::tcn::Layout;
use std::collections::HashMap;

/// An entry refused, with its index in the list.
#[derive(Clone, Debug, PartialEq)]
pub struct Refused {
    pub index: usize,
    pub why: String,
}

/// Frame times by image.
#[derive(Clone, Debug, Default)]
pub struct FrameTimes {
    by_name: HashMap<String, f64>,
    by_number: Vec<f64>,
}

fn stem(name: &str) -> &str {
    let base = name.rsplit('/').next().unwrap_or(name);
    base.rsplit_once('.').map(|(s, _)| s).unwrap_or(base)
}

/// Why a frame-times or AlphaPose file could not be read, naming it.
#[derive(Debug, thiserror::Error)]
pub enum PoseFileError {
    #[error("{file}: line {line}: `{text}` is not {expected}")]
    BadLine {
        file: String,
        line: usize,
        text: String,
        expected: &'static str,
    },
    #[error("{file}: no frame times")]
    NoTimes { file: String },
    #[error("{file}: not a JSON list of people (AlphaPose's format): {source}")]
    NotPeople {
        file: String,
        source: serde_json::Error,
    },
    #[error("{file}: not JSON: {source}")]
    NotJson {
        file: String,
        source: serde_json::Error,
    },
}

/// The latest frame time taken, s (within i64 nanoseconds).
const MAX_TIME_S: f64 = 9.0e9;

impl FrameTimes {
    /// Parses the times file; a bad line is an error naming it.
    pub fn parse(text: &str, file: &str) -> Result<Self, PoseFileError> {
        let mut t = FrameTimes::default();
        let bad = |i: usize, line: &str, expected| PoseFileError::BadLine {
            file: file.into(),
            line: i + 1,
            text: line.into(),
            expected,
        };
        for (i, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            match line.split_once(',') {
                Some((name, time)) => match time.trim().parse::<f64>() {
                    Ok(s) if (0.0..MAX_TIME_S).contains(&s) => {
                        t.by_name.insert(stem(name.trim()).to_string(), s);
                    }
                    _ if i == 0 => {} // a header
                    _ => return Err(bad(i, line, "image_id,time_s")),
                },
                None => match line.parse::<f64>() {
                    Ok(s) if (0.0..MAX_TIME_S).contains(&s) => t.by_number.push(s),
                    _ => return Err(bad(i, line, "a time in seconds")),
                },
            }
        }
        if t.by_name.is_empty() && t.by_number.is_empty() {
            return Err(PoseFileError::NoTimes { file: file.into() });
        }
        Ok(t)
    }

    pub fn get(&self, image_id: &str) -> Option<f64> {
        let s = stem(image_id);
        if let Some(t) = self.by_name.get(s) {
            return Some(*t);
        }
        let n: usize = s.parse().ok()?;
        self.by_number.get(n).copied()
    }
}

/// The largest keypoint coordinate or score taken, px.
const MAX_KEYPOINT: f64 = 1e6;

/// The most people one image may hold; more are refused (AlphaPose's
/// detector keeps a few dozen at most).
pub const MAX_PEOPLE_PER_IMAGE: usize = 64;

fn track_id(x: Option<f64>) -> Result<i32, String> {
    match x {
        Some(x) if x.fract() == 0.0 && (-1.0..=f64::from(i32::MAX)).contains(&x) => Ok(x as i32),
        _ => Err(format!("idx {x:?} is not a track id (an integer from -1)")),
    }
}

fn entry(
    e: &serde_json::Value,
    times: &FrameTimes,
    frame_id: &str,
) -> Result<(f64, PoseKeypoints), String> {
    let o = e.as_object().ok_or("not an object")?;
    let image = match o.get("image_id") {
        Some(serde_json::Value::String(s)) => s.clone(),
        Some(serde_json::Value::Number(n)) => n.to_string(),
        _ => return Err("no image_id".into()),
    };
    if let Some(c) = o.get("category_id") {
        if c.as_i64() != Some(1) {
            return Err(format!("category_id {c}, expected 1 (person)"));
        }
    }
    let kp = o
        .get("keypoints")
        .and_then(|k| k.as_array())
        .ok_or("no keypoints list")?;
    let layout = match kp.len() {
        78 => Layout::Halpe26,
        51 => Layout::Coco17,
        n => {
            return Err(format!(
                "keypoints has {n} values, expected 78 (halpe26) or 51 (coco17)"
            ))
        }
    };
    let mut vals = Vec::with_capacity(kp.len());
    for (i, v) in kp.iter().enumerate() {
        // Stored as f32: 1e308 is finite as f64 and infinite as f32.
        match v.as_f64() {
            Some(x) if x.abs() <= MAX_KEYPOINT => vals.push(x as f32),
            _ => {
                return Err(format!(
                    "keypoints[{i}] = {v} is not a number within +-{MAX_KEYPOINT}"
                ))
            }
        }
    }
    let score = match o.get("score") {
        None => 1.0,
        Some(s) => match s.as_f64() {
            Some(x) if x.abs() <= MAX_KEYPOINT => x as f32,
            _ => return Err(format!("score {s} is not a number within +-{MAX_KEYPOINT}")),
        },
    };
    let track = match o.get("idx") {
        None | Some(serde_json::Value::Null) => -1,
        Some(serde_json::Value::Number(n)) => track_id(n.as_f64())?,
        Some(serde_json::Value::Array(a)) if a.len() == 1 => track_id(a[0].as_f64())?,
        Some(serde_json::Value::Array(_)) => {
            return Err("idx is a list, but not of one number".into())
        }
        Some(other) => return Err(format!("idx {other} is not a track id")),
    };
    let t = times
        .get(&image)
        .ok_or_else(|| format!("image_id `{image}` has no time in the frame times"))?;
    let ns = ballrig_timing::time::ns(t);
    let mut msg = PoseKeypoints {
        header: Header::new(ns, frame_id.to_string()),
        layout: layout.name().into(),
        track_id: track,
        box_score: score,
        ..Default::default()
    };
    for k in vals.chunks_exact(3) {
        msg.x.push(k[0]);
        msg.y.push(k[1]);
        msg.score.push(k[2]);
    }
    Ok((t, msg))
}

/// Pose messages with their capture time (s), sorted by time.
pub type Poses = Vec<(f64, PoseKeypoints)>;

/// Parses AlphaPose's result file into pose messages (sorted by time) and
/// the entries refused. A file that is not a JSON list is an error.
pub fn parse(
    text: &str,
    file: &str,
    times: &FrameTimes,
    camera: u8,
) -> Result<(Poses, Vec<Refused>), PoseFileError> {
    use serde::de::{Deserializer, SeqAccess, Visitor};
    // The list is read one entry at a time: memory follows what is kept,
    // not the file (a file of 1e5 people in one image took 625 MB).
    struct People<'a> {
        times: &'a FrameTimes,
        frame_id: String,
        ok: Poses,
        refused: Vec<Refused>,
        per_image: HashMap<String, usize>,
    }
    impl<'de> Visitor<'de> for &mut People<'_> {
        type Value = ();
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a JSON list of people (AlphaPose's format)")
        }
        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
            let mut index = 0;
            while let Some(e) = seq.next_element::<serde_json::Value>()? {
                let image = match e.get("image_id") {
                    Some(serde_json::Value::String(s)) => s.clone(),
                    Some(other) => other.to_string(),
                    None => String::new(),
                };
                let n = self.per_image.entry(image.clone()).or_insert(0);
                *n += 1;
                if *n > MAX_PEOPLE_PER_IMAGE {
                    self.refused.push(Refused {
                        index,
                        why: format!("more than {MAX_PEOPLE_PER_IMAGE} people in image `{image}`"),
                    });
                } else {
                    match entry(&e, self.times, &self.frame_id) {
                        Ok(m) => self.ok.push(m),
                        Err(why) => self.refused.push(Refused { index, why }),
                    }
                }
                index += 1;
            }
            Ok(())
        }
    }
    let mut people = People {
        times,
        frame_id: format!("camera_{camera}"),
        ok: Vec::new(),
        refused: Vec::new(),
        per_image: HashMap::new(),
    };
    let mut de = serde_json::Deserializer::from_str(text);
    let file = file.to_string();
    de.deserialize_seq(&mut people).map_err(|source| {
        if source.is_data() {
            PoseFileError::NotPeople {
                file: file.clone(),
                source,
            }
        } else {
            PoseFileError::NotJson {
                file: file.clone(),
                source,
            }
        }
    })?;
    de.end()
        .map_err(|source| PoseFileError::NotJson { file, source })?;
    let People {
        mut ok, refused, ..
    } = people;
    ok.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok((ok, refused))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn person(image: &str, n: usize, idx: serde_json::Value) -> serde_json::Value {
        let kp: Vec<f64> = (0..n)
            .flat_map(|i| [i as f64, 2.0 * i as f64, 0.9])
            .collect();
        serde_json::json!({"image_id": image, "category_id": 1, "keypoints": kp,
            "score": 2.5, "box": [1, 2, 3, 4], "idx": idx})
    }

    #[test]
    fn both_layouts_and_every_idx_spelling_read() {
        let times = FrameTimes::parse("0.5\n0.6\n", "t.txt").unwrap();
        let text = serde_json::json!([
            person("1.jpg", 26, serde_json::json!(3)),
            person("0.jpg", 17, serde_json::json!([4.0])),
        ])
        .to_string();
        let (ok, bad) = parse(&text, "a.json", &times, 6).unwrap();
        assert!(bad.is_empty(), "{bad:?}");
        assert_eq!(ok[0].0, 0.5);
        assert_eq!(ok[0].1.layout, "coco17");
        assert_eq!(ok[0].1.track_id, 4);
        assert_eq!(ok[1].1.x.len(), 26);
        assert_eq!(ok[1].1.y[5], 10.0);
        assert_eq!(ok[1].1.header.frame_id, "camera_6");
    }

    #[test]
    fn bad_entries_are_refused_by_index() {
        let times = FrameTimes::parse("image_id,time\nf0.png,1.0\n", "t.csv").unwrap();
        let mut short = person("f0.png", 26, serde_json::json!(1));
        short["keypoints"].as_array_mut().unwrap().pop();
        let text = serde_json::json!([
            person("f0.png", 26, serde_json::json!(1)),
            short,
            person("f9.png", 26, serde_json::json!(1)),
            serde_json::json!({"image_id": "f0.png", "category_id": 2, "keypoints": []}),
            serde_json::json!("x"),
        ])
        .to_string();
        let (ok, bad) = parse(&text, "a.json", &times, 6).unwrap();
        assert_eq!(ok.len(), 1);
        let idx: Vec<usize> = bad.iter().map(|r| r.index).collect();
        assert_eq!(idx, vec![1, 2, 3, 4]);
        assert!(bad[0].why.contains("77 values"), "{}", bad[0].why);
        assert!(bad[1].why.contains("f9.png"), "{}", bad[1].why);
        assert!(parse("{}", "a.json", &times, 6).is_err());
        assert!(FrameTimes::parse("0.1\nabc\n", "t.txt")
            .unwrap_err()
            .to_string()
            .contains("line 2"));
    }

    #[test]
    fn values_past_f32_track_ids_past_i32_and_crowded_images_are_refused() {
        let times = FrameTimes::parse("0.5\n", "t.txt").unwrap();
        let mut huge = person("0.jpg", 26, serde_json::json!(1));
        huge["keypoints"][4] = serde_json::json!(1e308);
        let mut crowd: Vec<serde_json::Value> = (0..MAX_PEOPLE_PER_IMAGE + 6)
            .map(|i| person("0.jpg", 17, serde_json::json!(i)))
            .collect();
        crowd.insert(0, huge);
        crowd.insert(1, person("0.jpg", 17, serde_json::json!(1e300)));
        let (ok, bad) = parse(
            &serde_json::Value::from(crowd).to_string(),
            "a.json",
            &times,
            6,
        )
        .unwrap();
        assert!(bad[0].why.contains("keypoints[4]"), "{}", bad[0].why);
        assert!(bad[1].why.contains("not a track id"), "{}", bad[1].why);
        // The first 64 entries of the image are taken (two of them bad),
        // the rest refused for the crowd.
        assert_eq!(ok.len(), MAX_PEOPLE_PER_IMAGE - 2);
        assert_eq!(bad.len(), 2 + 8);
        assert!(bad[2].why.contains("more than 64 people"), "{}", bad[2].why);
        assert!(ok.iter().all(|(_, m)| m.x.iter().all(|x| x.is_finite())));
        assert!(FrameTimes::parse("1e300\n", "t.txt").is_err());
    }
}
