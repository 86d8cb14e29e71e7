//! Writes a session: plain ROS 2 MCAP, zstd chunks, summary and statistics.
//!
//! The file is written as `<path>.partial` and renamed on `finish`, so a
//! reader never sees a half-written session under the final name.

use super::msgdef;
use super::msgs::RosEncode;
use mcap::records::{MessageHeader, Metadata};
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// Why a session could not be written, naming the file.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    #[error("{path}: cannot create: {source}")]
    Create {
        path: String,
        source: std::io::Error,
    },
    /// A record could not be written (a full disk, say).
    #[error("{path}: {source}")]
    Mcap {
        path: String,
        source: mcap::McapError,
    },
    #[error("{path}: cannot rename: {source}")]
    Rename {
        path: String,
        source: std::io::Error,
    },
}

/// Name of the session's metadata record.
pub const SESSION_METADATA: &str = "ballrig.session";

pub struct SessionWriter {
    writer: mcap::Writer<BufWriter<File>>,
    schemas: HashMap<&'static str, u16>,
    channels: HashMap<String, u16>,
    sequence: u32,
    tmp: PathBuf,
    path: PathBuf,
}

impl SessionWriter {
    /// Creates the file and writes the `ballrig.session` metadata
    /// (`format_version` is added; give `ground_z`, `source` and any others).
    pub fn create(path: &Path, metadata: &BTreeMap<String, String>) -> Result<Self, WriteError> {
        let mut tmp = path.as_os_str().to_owned();
        tmp.push(".partial");
        let tmp = PathBuf::from(tmp);
        let file = File::create(&tmp).map_err(|source| WriteError::Create {
            path: tmp.display().to_string(),
            source,
        })?;
        let mcap_err = |source| WriteError::Mcap {
            path: tmp.display().to_string(),
            source,
        };
        let mut writer = mcap::WriteOptions::new()
            .profile("ros2")
            .library("ballrig")
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(3)
            .chunk_size(Some(512 * 1024))
            .create(BufWriter::new(file))
            .map_err(mcap_err)?;
        let mut meta = metadata.clone();
        meta.insert("format_version".into(), "1".into());
        meta.entry("ground_z".into()).or_insert_with(|| "0".into());
        writer
            .write_metadata(&Metadata {
                name: SESSION_METADATA.into(),
                metadata: meta,
            })
            .map_err(mcap_err)?;
        Ok(Self {
            writer,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            sequence: 0,
            tmp,
            path: path.to_path_buf(),
        })
    }

    fn err(&self) -> impl FnOnce(mcap::McapError) -> WriteError + '_ {
        |source| WriteError::Mcap {
            path: self.tmp.display().to_string(),
            source,
        }
    }

    fn channel<M: RosEncode>(&mut self, topic: &str) -> Result<u16, WriteError> {
        if let Some(&id) = self.channels.get(topic) {
            return Ok(id);
        }
        let schema = match self.schemas.get(M::TYPE) {
            Some(&id) => id,
            None => {
                let text = msgdef::full_definition(M::TYPE);
                let id = self
                    .writer
                    .add_schema(M::TYPE, "ros2msg", text.as_bytes())
                    .map_err(|source| WriteError::Mcap {
                        path: self.tmp.display().to_string(),
                        source,
                    })?;
                self.schemas.insert(M::TYPE, id);
                id
            }
        };
        let mut meta = BTreeMap::new();
        meta.insert(
            "offered_qos_profiles".to_string(),
            super::qos::for_topic(topic).yaml(),
        );
        let id = self
            .writer
            .add_channel(schema, topic, "cdr", &meta)
            .map_err(|source| WriteError::Mcap {
                path: self.tmp.display().to_string(),
                source,
            })?;
        self.channels.insert(topic.to_string(), id);
        Ok(id)
    }

    /// Writes one message. Times in ns: `log_time` on the central computer's
    /// clock, `publish_time` on the sender's.
    pub fn write<M: RosEncode>(
        &mut self,
        topic: &str,
        log_time: u64,
        publish_time: u64,
        msg: &M,
    ) -> Result<(), WriteError> {
        let channel_id = self.channel::<M>(topic)?;
        self.sequence = self.sequence.wrapping_add(1);
        let r = self.writer.write_to_known_channel(
            &MessageHeader {
                channel_id,
                sequence: self.sequence,
                log_time,
                publish_time,
            },
            &msg.to_cdr(),
        );
        r.map_err(self.err())
    }

    /// Writes the cameras' calibration at `t0` (ns): `/tf_static`, then each
    /// camera's `camera_info`, as a session's head holds them.
    pub fn write_calibration<'c>(
        &mut self,
        cams: impl IntoIterator<Item = &'c ballrig_estimator::camera::Camera> + Clone,
        t0: u64,
    ) -> Result<(), WriteError> {
        use super::calibration::{camera_info_of, frame_name, transform_of};
        let transforms = cams
            .clone()
            .into_iter()
            .map(|c| transform_of(c, t0 as i64))
            .collect();
        self.write("/tf_static", t0, t0, &super::msgs::TfMessage { transforms })?;
        for c in cams {
            self.write(
                &format!("/{}/camera_info", frame_name(c.id)),
                t0,
                t0,
                &camera_info_of(c, t0 as i64),
            )?;
        }
        Ok(())
    }

    /// Writes a record as read from a session, to its topic, with its times.
    pub fn write_record(&mut self, rec: &super::Record) -> Result<(), WriteError> {
        use super::Payload;
        let (l, p) = (rec.log_time, rec.publish_time);
        match &rec.payload {
            Payload::Detection { camera, det } => {
                self.write(&format!("/camera_{camera}/ball"), l, p, det)
            }
            Payload::CameraInfo { camera, info } => self.write(
                &format!("/camera_{camera}/camera_info"),
                l,
                p,
                info.as_ref(),
            ),
            Payload::Tf(m) => self.write("/tf_static", l, p, m),
            Payload::Pose(m) => self.write("/pose/keypoints", l, p, m),
            Payload::Shot(m) => self.write("/shots", l, p, m),
            Payload::TruthBall(m) => self.write("/truth/ball", l, p, m),
            Payload::TruthBounce(m) => self.write("/truth/bounce", l, p, m),
            Payload::TruthSpin(m) => self.write("/truth/spin", l, p, m),
        }
    }

    /// Adds a metadata record (e.g. a replay's completion).
    pub fn write_metadata(
        &mut self,
        name: &str,
        metadata: BTreeMap<String, String>,
    ) -> Result<(), WriteError> {
        let r = self.writer.write_metadata(&Metadata {
            name: name.into(),
            metadata,
        });
        r.map_err(self.err())
    }

    /// Writes the summary and moves the file to its final name.
    pub fn finish(mut self) -> Result<PathBuf, WriteError> {
        let r = self.writer.finish();
        r.map_err(self.err())?;
        drop(self.writer);
        std::fs::rename(&self.tmp, &self.path).map_err(|source| WriteError::Rename {
            path: self.path.display().to_string(),
            source,
        })?;
        Ok(self.path)
    }
}
