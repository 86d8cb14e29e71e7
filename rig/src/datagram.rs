//! The camera hosts' datagram format (version 1), which `ballrig serve`
//! listens for and the replay's `udp` transport sends. Little-endian, fixed
//! size, CRC-32 (IEEE) over everything before it.
//!
//! | offset | field | type |
//! |---|---|---|
//! | 0 | magic `BRGD` | 4 bytes |
//! | 4 | version (1) | u8 |
//! | 5 | kind: 1 detection, 2 shot event, 3 pose | u8 |
//! | 6 | camera index | u8 |
//! | 7 | copy (0, or 1 for a network duplicate; informative) | u8 |
//! | 8 | sequence number | u64 |
//! | 16 | wire time: sender's CLOCK_MONOTONIC when it entered the network, ns | i64 |
//! | 24 | stamp: exposure (detection) or contact (shot), ns | i64 |
//! | 32 | frame counter (detection) or shot id (shot) | u32 |
//! | 36 | reserved, 0 | u32 |
//! | 40 | u, px | f64 |
//! | 48 | v, px | f64 |
//! | 56 | radius, px | f32 |
//! | 60 | confidence | f32 |
//! | 64 | reserved, 0 | u32 |
//! | 68 | CRC-32 of bytes 0..68 | u32 |
//!
//! Pose datagrams (kind 3, 104 bytes; the pose camera's host sends one per
//! person per frame, the keypoints the TCN needs): bytes 0..24 as above
//! (camera: the pose camera's index), 24 capture time (ns, i64), 32
//! AlphaPose track id (i32), 36 reserved (u32), 40 five keypoints as (u, v,
//! score) f32 triples: left shoulder, right shoulder, right elbow, right
//! wrist, hip centre; 100 CRC-32 of bytes 0..100.
//!
//! Predictions (`BRGP`, version 1, 164 bytes): 0 magic, 4 version, 5 flags
//! (bit 0 first known, 1 first observed, 2 second known, 3 second
//! observed, 4 no track: the tracker states nothing), 6 bounces seen, 7
//! reserved byte, 8 sequence of the newest detection used (u64), 16
//! estimate time (f64, s), 24 position, 48 velocity, 72 spin (3 x f64
//! each), 96 first landing (x, y, z, t), 128 second landing (x, y, z, t),
//! 160 CRC-32 of bytes 0..160.
//!
//! Hello (`BRGH`, version 1, 56 bytes), optional, from a tracker: 0 magic,
//! 4 version, 5..8 reserved, 8 name (UTF-8, zero-padded, 32 bytes), 40
//! version (UTF-8, zero-padded, 12 bytes), 52 CRC-32 of bytes 0..52.
//!
//! docs/protocol.md is the contract written out; this file is its
//! reference implementation.

pub const DETECTION_SIZE: usize = 72;
pub const POSE_SIZE: usize = 104;
/// The largest datagram of any kind.
pub const MAX_SIZE: usize = POSE_SIZE;
pub const PREDICTION_SIZE: usize = 164;
pub const MAGIC: &[u8; 4] = b"BRGD";
pub const PREDICTION_MAGIC: &[u8; 4] = b"BRGP";
pub const HELLO_MAGIC: &[u8; 4] = b"BRGH";
pub const HELLO_SIZE: usize = 56;
/// Prediction flag: no track stands, the tracker states nothing.
pub const NO_TRACK: u8 = 16;
pub const VERSION: u8 = 1;

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Payload {
    Detection {
        camera: u8,
        stamp_ns: i64,
        frame: u32,
        u: f64,
        v: f64,
        radius: f32,
        confidence: f32,
    },
    Shot {
        id: u32,
        contact_ns: i64,
    },
    Pose {
        camera: u8,
        stamp_ns: i64,
        track: i32,
        kp: [[f32; 3]; 5],
    },
}

/// An encoded datagram: its bytes are `&enc[..]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Encoded {
    buf: [u8; MAX_SIZE],
    len: usize,
}

impl std::ops::Deref for Encoded {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        &self.buf[..self.len]
    }
}

impl std::ops::DerefMut for Encoded {
    fn deref_mut(&mut self) -> &mut [u8] {
        &mut self.buf[..self.len]
    }
}

/// Size of a datagram of this kind.
fn size_of_kind(kind: u8) -> Option<usize> {
    match kind {
        1 | 2 => Some(DETECTION_SIZE),
        3 => Some(POSE_SIZE),
        _ => None,
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Datagram {
    pub seq: u64,
    pub wire_ns: i64,
    pub copy: u8,
    pub payload: Payload,
}

/// Why a datagram was dropped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum DatagramError {
    #[error("{got} bytes: shorter than the {want}-byte datagram")]
    Truncated { got: usize, want: usize },
    #[error("{got} bytes: longer than the {want}-byte datagram")]
    Oversized { got: usize, want: usize },
    #[error("magic {0:02x?}, expected `BRGD`")]
    WrongMagic([u8; 4]),
    #[error("version {0}, expected {VERSION}")]
    Version(u8),
    #[error("CRC-32 {got:08x}, computed {want:08x}")]
    Checksum { got: u32, want: u32 },
    #[error("unknown kind {0}")]
    Kind(u8),
}

impl DatagramError {
    /// The damage's name, as the counters and the results call it.
    pub fn name(&self) -> &'static str {
        match self {
            DatagramError::Truncated { .. } => "truncated",
            DatagramError::Oversized { .. } => "oversized",
            DatagramError::WrongMagic(_) => "wrong_magic",
            DatagramError::Version(_) => "bad_version",
            DatagramError::Checksum { .. } => "bad_checksum",
            DatagramError::Kind(_) => "unknown_kind",
        }
    }
}

impl Datagram {
    pub fn encode(&self) -> Encoded {
        let mut b = [0u8; MAX_SIZE];
        b[0..4].copy_from_slice(MAGIC);
        b[4] = VERSION;
        b[7] = self.copy;
        b[8..16].copy_from_slice(&self.seq.to_le_bytes());
        b[16..24].copy_from_slice(&self.wire_ns.to_le_bytes());
        match self.payload {
            Payload::Detection {
                camera,
                stamp_ns,
                frame,
                u,
                v,
                radius,
                confidence,
            } => {
                b[5] = 1;
                b[6] = camera;
                b[24..32].copy_from_slice(&stamp_ns.to_le_bytes());
                b[32..36].copy_from_slice(&frame.to_le_bytes());
                b[40..48].copy_from_slice(&u.to_le_bytes());
                b[48..56].copy_from_slice(&v.to_le_bytes());
                b[56..60].copy_from_slice(&radius.to_le_bytes());
                b[60..64].copy_from_slice(&confidence.to_le_bytes());
            }
            Payload::Shot { id, contact_ns } => {
                b[5] = 2;
                b[24..32].copy_from_slice(&contact_ns.to_le_bytes());
                b[32..36].copy_from_slice(&id.to_le_bytes());
            }
            Payload::Pose {
                camera,
                stamp_ns,
                track,
                kp,
            } => {
                b[5] = 3;
                b[6] = camera;
                b[24..32].copy_from_slice(&stamp_ns.to_le_bytes());
                b[32..36].copy_from_slice(&track.to_le_bytes());
                for (i, x) in kp.iter().flatten().enumerate() {
                    b[40 + 4 * i..44 + 4 * i].copy_from_slice(&x.to_le_bytes());
                }
            }
        }
        let len = size_of_kind(b[5]).expect("a known kind");
        let crc = crc32fast::hash(&b[..len - 4]);
        b[len - 4..len].copy_from_slice(&crc.to_le_bytes());
        Encoded { buf: b, len }
    }

    pub fn decode(b: &[u8]) -> Result<Datagram, DatagramError> {
        // Magic, version and kind first: the kind says how long it must be.
        if b.len() < 6 {
            return Err(DatagramError::Truncated {
                got: b.len(),
                want: DETECTION_SIZE,
            });
        }
        let magic: [u8; 4] = b[0..4].try_into().unwrap();
        if &magic != MAGIC {
            return Err(DatagramError::WrongMagic(magic));
        }
        if b[4] != VERSION {
            return Err(DatagramError::Version(b[4]));
        }
        let want = size_of_kind(b[5]).ok_or(DatagramError::Kind(b[5]))?;
        if b.len() < want {
            return Err(DatagramError::Truncated { got: b.len(), want });
        }
        if b.len() > want {
            return Err(DatagramError::Oversized { got: b.len(), want });
        }
        let got = u32::from_le_bytes(b[want - 4..want].try_into().unwrap());
        let crc = crc32fast::hash(&b[..want - 4]);
        if got != crc {
            return Err(DatagramError::Checksum { got, want: crc });
        }
        let i64_at = |o: usize| i64::from_le_bytes(b[o..o + 8].try_into().unwrap());
        let u32_at = |o: usize| u32::from_le_bytes(b[o..o + 4].try_into().unwrap());
        let f64_at = |o: usize| f64::from_le_bytes(b[o..o + 8].try_into().unwrap());
        let f32_at = |o: usize| f32::from_le_bytes(b[o..o + 4].try_into().unwrap());
        let payload = match b[5] {
            1 => Payload::Detection {
                camera: b[6],
                stamp_ns: i64_at(24),
                frame: u32_at(32),
                u: f64_at(40),
                v: f64_at(48),
                radius: f32_at(56),
                confidence: f32_at(60),
            },
            2 => Payload::Shot {
                id: u32_at(32),
                contact_ns: i64_at(24),
            },
            3 => {
                let mut kp = [[0f32; 3]; 5];
                for (i, x) in kp.iter_mut().flatten().enumerate() {
                    *x = f32_at(40 + 4 * i);
                }
                Payload::Pose {
                    camera: b[6],
                    stamp_ns: i64_at(24),
                    track: u32_at(32) as i32,
                    kp,
                }
            }
            k => return Err(DatagramError::Kind(k)),
        };
        Ok(Datagram {
            seq: u64::from_le_bytes(b[8..16].try_into().unwrap()),
            wire_ns: i64_at(16),
            copy: b[7],
            payload,
        })
    }
}

/// A landing prediction as sent by `ballrig serve`.
pub fn encode_prediction(
    seq: u64,
    e: &ballrig_estimator::tracker::Estimate,
) -> [u8; PREDICTION_SIZE] {
    let mut b = [0u8; PREDICTION_SIZE];
    b[0..4].copy_from_slice(PREDICTION_MAGIC);
    b[4] = VERSION;
    let mut flags = 0u8;
    if let Some(f) = e.first {
        flags |= 1 | if f.observed { 2 } else { 0 };
    }
    if let Some(s) = e.second {
        flags |= 4 | if s.observed { 8 } else { 0 };
    }
    b[5] = flags;
    b[6] = e.bounces;
    b[8..16].copy_from_slice(&seq.to_le_bytes());
    let mut o = 16;
    let mut put = |x: f64, b: &mut [u8; PREDICTION_SIZE]| {
        b[o..o + 8].copy_from_slice(&x.to_le_bytes());
        o += 8;
    };
    put(e.t, &mut b);
    for v in [e.state.p, e.state.v, e.state.w] {
        for k in 0..3 {
            put(v[k], &mut b);
        }
    }
    for l in [e.first, e.second] {
        let (p, t) = l.map(|l| (l.p, l.t)).unwrap_or_default();
        for k in 0..3 {
            put(p[k], &mut b);
        }
        put(t, &mut b);
    }
    debug_assert_eq!(o, PREDICTION_SIZE - 4);
    let crc = crc32fast::hash(&b[..PREDICTION_SIZE - 4]);
    b[PREDICTION_SIZE - 4..].copy_from_slice(&crc.to_le_bytes());
    b
}

/// A prediction datagram, decoded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Prediction {
    pub seq: u64,
    pub flags: u8,
    pub bounces: u8,
    pub t: f64,
    pub p: [f64; 3],
    pub v: [f64; 3],
    pub w: [f64; 3],
    /// (x, y, z, t) of the first and second landings; zeros where the
    /// flags say unknown.
    pub first: [f64; 4],
    pub second: [f64; 4],
}

/// Checks a tracker's datagram of one fixed size: its length, magic,
/// version and CRC-32.
fn fixed(b: &[u8], magic: &[u8; 4], size: usize) -> Result<(), DatagramError> {
    if b.len() < size {
        return Err(DatagramError::Truncated {
            got: b.len(),
            want: size,
        });
    }
    if b.len() > size {
        return Err(DatagramError::Oversized {
            got: b.len(),
            want: size,
        });
    }
    if &b[0..4] != magic {
        return Err(DatagramError::WrongMagic(b[0..4].try_into().unwrap()));
    }
    if b[4] != VERSION {
        return Err(DatagramError::Version(b[4]));
    }
    let got = u32::from_le_bytes(b[size - 4..].try_into().unwrap());
    let want = crc32fast::hash(&b[..size - 4]);
    if got != want {
        return Err(DatagramError::Checksum { got, want });
    }
    Ok(())
}

impl Prediction {
    pub fn decode(b: &[u8]) -> Result<Prediction, DatagramError> {
        fixed(b, PREDICTION_MAGIC, PREDICTION_SIZE)?;
        let f = |o: usize| f64::from_le_bytes(b[o..o + 8].try_into().unwrap());
        let v3 = |o: usize| [f(o), f(o + 8), f(o + 16)];
        let v4 = |o: usize| [f(o), f(o + 8), f(o + 16), f(o + 24)];
        Ok(Prediction {
            seq: u64::from_le_bytes(b[8..16].try_into().unwrap()),
            flags: b[5],
            bounces: b[6],
            t: f(16),
            p: v3(24),
            v: v3(48),
            w: v3(72),
            first: v4(96),
            second: v4(128),
        })
    }
}

/// A prediction that states nothing: no track stands after detection `seq`.
pub fn encode_no_track(seq: u64) -> [u8; PREDICTION_SIZE] {
    let mut b = [0u8; PREDICTION_SIZE];
    b[0..4].copy_from_slice(PREDICTION_MAGIC);
    b[4] = VERSION;
    b[5] = NO_TRACK;
    b[8..16].copy_from_slice(&seq.to_le_bytes());
    let crc = crc32fast::hash(&b[..PREDICTION_SIZE - 4]);
    b[PREDICTION_SIZE - 4..].copy_from_slice(&crc.to_le_bytes());
    b
}

impl Prediction {
    /// What the tracker stated, as the rig's own trackers state it; `None`
    /// when no track stands.
    pub fn estimate(&self) -> Option<ballrig_estimator::tracker::Estimate> {
        use ballrig_estimator::physics::{BallState, Vec3};
        use ballrig_estimator::tracker::{Estimate, LandingEstimate};
        if self.flags & NO_TRACK != 0 {
            return None;
        }
        let v = |a: [f64; 3]| Vec3::new(a[0], a[1], a[2]);
        let landing = |l: [f64; 4], known: u8, observed: u8| {
            (self.flags & known != 0).then(|| LandingEstimate {
                p: Vec3::new(l[0], l[1], l[2]),
                t: l[3],
                observed: self.flags & observed != 0,
            })
        };
        Some(Estimate {
            t: self.t,
            state: BallState {
                p: v(self.p),
                v: v(self.v),
                w: v(self.w),
            },
            first: landing(self.first, 1, 2),
            second: landing(self.second, 4, 8),
            bounces: self.bounces,
        })
    }
}

/// A tracker's name and version, which it may send the rig first.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Hello {
    pub name: String,
    pub version: String,
}

impl Hello {
    pub fn encode(&self) -> [u8; HELLO_SIZE] {
        let mut b = [0u8; HELLO_SIZE];
        b[0..4].copy_from_slice(HELLO_MAGIC);
        b[4] = VERSION;
        let put = |b: &mut [u8; HELLO_SIZE], at: usize, n: usize, s: &str| {
            // Cut on a character boundary so the field stays UTF-8.
            let mut end = s.len().min(n);
            while !s.is_char_boundary(end) {
                end -= 1;
            }
            b[at..at + end].copy_from_slice(&s.as_bytes()[..end]);
        };
        put(&mut b, 8, 32, &self.name);
        put(&mut b, 40, 12, &self.version);
        let crc = crc32fast::hash(&b[..HELLO_SIZE - 4]);
        b[HELLO_SIZE - 4..].copy_from_slice(&crc.to_le_bytes());
        b
    }

    pub fn decode(b: &[u8]) -> Result<Hello, DatagramError> {
        fixed(b, HELLO_MAGIC, HELLO_SIZE)?;
        let text = |r: &[u8]| {
            let end = r.iter().position(|&c| c == 0).unwrap_or(r.len());
            String::from_utf8_lossy(&r[..end]).into_owned()
        };
        Ok(Hello {
            name: text(&b[8..40]),
            version: text(&b[40..52]),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_prediction_encodes_in_its_size_and_decodes_back() {
        use ballrig_estimator::physics::{BallState, Vec3};
        use ballrig_estimator::tracker::{Estimate, LandingEstimate};
        let e = Estimate {
            t: 1.25,
            state: BallState {
                p: Vec3::new(1.0, 2.0, 3.0),
                v: Vec3::new(-20.0, 0.5, 4.0),
                w: Vec3::new(10.0, -30.0, 5.0),
            },
            first: Some(LandingEstimate {
                p: Vec3::new(-5.0, 1.0, 0.033),
                t: 1.6,
                observed: false,
            }),
            second: None,
            bounces: 0,
        };
        let b = encode_prediction(41, &e);
        let p = Prediction::decode(&b).unwrap();
        assert_eq!((p.seq, p.flags, p.bounces, p.t), (41, 1, 0, 1.25));
        assert_eq!(p.p, [1.0, 2.0, 3.0]);
        assert_eq!(p.v, [-20.0, 0.5, 4.0]);
        assert_eq!(p.w, [10.0, -30.0, 5.0]);
        assert_eq!(p.first, [-5.0, 1.0, 0.033, 1.6]);
        assert_eq!(p.second, [0.0; 4]);
        let mut c = b;
        c[100] ^= 1;
        assert!(matches!(
            Prediction::decode(&c),
            Err(DatagramError::Checksum { .. })
        ));
        assert!(matches!(
            Prediction::decode(&b[..132]),
            Err(DatagramError::Truncated { got: 132, .. })
        ));
    }

    #[test]
    fn round_trip_and_every_kind_of_damage() {
        let d = Datagram {
            seq: 77,
            wire_ns: 123_456_789,
            copy: 0,
            payload: Payload::Detection {
                camera: 4,
                stamp_ns: 5_000_000_001,
                frame: 9,
                u: 700.5,
                v: 12.25,
                radius: 3.5,
                confidence: 0.75,
            },
        };
        let b = d.encode();
        assert_eq!(Datagram::decode(&b), Ok(d));
        assert_eq!(
            Datagram::decode(&b[..40]),
            Err(DatagramError::Truncated { got: 40, want: 72 })
        );
        assert_eq!(
            Datagram::decode(&b[..3]),
            Err(DatagramError::Truncated { got: 3, want: 72 })
        );
        let mut long = b.to_vec();
        long.push(0);
        assert_eq!(
            Datagram::decode(&long),
            Err(DatagramError::Oversized { got: 73, want: 72 })
        );
        let mut k = b;
        k[5] = 9;
        assert_eq!(Datagram::decode(&k), Err(DatagramError::Kind(9)));
        let mut m = b;
        m[0] = b'X';
        assert!(matches!(
            Datagram::decode(&m),
            Err(DatagramError::WrongMagic(_))
        ));
        let mut v = b;
        v[4] = 2;
        assert_eq!(Datagram::decode(&v), Err(DatagramError::Version(2)));
        let mut c = b;
        c[45] ^= 1;
        assert!(matches!(
            Datagram::decode(&c),
            Err(DatagramError::Checksum { .. })
        ));
        let s = Datagram {
            payload: Payload::Shot {
                id: 3,
                contact_ns: 42,
            },
            ..d
        };
        assert_eq!(Datagram::decode(&s.encode()), Ok(s));
        let p = Datagram {
            payload: Payload::Pose {
                camera: 6,
                stamp_ns: 1_000_000_007,
                track: -1,
                kp: [[1.5, 2.5, 0.9]; 5],
            },
            ..d
        };
        let pb = p.encode();
        assert_eq!(pb.len(), POSE_SIZE);
        assert_eq!(Datagram::decode(&pb), Ok(p));
        // A pose cut to a detection's length is a truncated pose.
        assert_eq!(
            Datagram::decode(&pb[..72]),
            Err(DatagramError::Truncated { got: 72, want: 104 })
        );
    }
}

/// The golden datagrams: the same values the Python client
/// (clients/python/ballrig_wire.py, checked by tests/interop/test_wire.py)
/// encodes to the same bytes and decodes back.
#[cfg(test)]
mod golden {
    use super::*;
    use ballrig_estimator::physics::{BallState, Vec3};
    use ballrig_estimator::tracker::{Estimate, LandingEstimate};
    use serde_json::json;

    fn hex(b: &[u8]) -> String {
        b.iter().map(|x| format!("{x:02x}")).collect()
    }

    fn cases() -> serde_json::Value {
        let det = Datagram {
            seq: 77,
            wire_ns: 123_456_789,
            copy: 1,
            payload: Payload::Detection {
                camera: 4,
                stamp_ns: 5_000_000_001,
                frame: 9,
                u: 700.5,
                v: 12.25,
                radius: 3.5,
                confidence: 0.75,
            },
        };
        let shot = Datagram {
            seq: 78,
            wire_ns: -5,
            copy: 0,
            payload: Payload::Shot {
                id: 3,
                contact_ns: 2_000_000_000,
            },
        };
        let pose = Datagram {
            seq: 79,
            wire_ns: 42,
            copy: 0,
            payload: Payload::Pose {
                camera: 6,
                stamp_ns: 1_000_000_007,
                track: -1,
                kp: [
                    [1.5, 2.5, 0.5],
                    [3.0, 4.0, 0.25],
                    [5.5, 6.5, 1.0],
                    [7.0, 8.0, 0.125],
                    [9.5, 10.5, 0.0],
                ],
            },
        };
        let est = Estimate {
            t: 1.25,
            state: BallState {
                p: Vec3::new(1.0, 2.0, 3.0),
                v: Vec3::new(-20.0, 0.5, 4.0),
                w: Vec3::new(10.0, -30.0, 5.0),
            },
            first: Some(LandingEstimate {
                p: Vec3::new(-5.0, 1.0, 0.033),
                t: 1.6,
                observed: true,
            }),
            second: Some(LandingEstimate {
                p: Vec3::new(-11.0, 2.0, 0.033),
                t: 2.4,
                observed: false,
            }),
            bounces: 1,
        };
        let hello = Hello {
            name: "ballrig serve".into(),
            version: "0.1.0".into(),
        };
        json!([
            {"kind": "detection", "seq": 77, "wire_ns": 123456789, "copy": 1, "camera": 4,
             "stamp_ns": 5000000001i64, "frame": 9, "u": 700.5, "v": 12.25, "radius": 3.5,
             "confidence": 0.75, "hex": hex(&det.encode())},
            {"kind": "shot", "seq": 78, "wire_ns": -5, "copy": 0, "id": 3,
             "contact_ns": 2000000000i64, "hex": hex(&shot.encode())},
            {"kind": "pose", "seq": 79, "wire_ns": 42, "copy": 0, "camera": 6,
             "stamp_ns": 1000000007i64, "track": -1,
             "kp": [[1.5, 2.5, 0.5], [3.0, 4.0, 0.25], [5.5, 6.5, 1.0], [7.0, 8.0, 0.125], [9.5, 10.5, 0.0]],
             "hex": hex(&pose.encode())},
            {"kind": "prediction", "seq": 41, "t": 1.25, "p": [1.0, 2.0, 3.0],
             "v": [-20.0, 0.5, 4.0], "w": [10.0, -30.0, 5.0], "first": [-5.0, 1.0, 0.033, 1.6],
             "first_observed": true, "second": [-11.0, 2.0, 0.033, 2.4],
             "second_observed": false, "bounces": 1, "no_track": false,
             "hex": hex(&encode_prediction(41, &est))},
            {"kind": "prediction", "seq": 42, "no_track": true, "hex": hex(&encode_no_track(42))},
            {"kind": "hello", "name": "ballrig serve", "version": "0.1.0", "hex": hex(&hello.encode())},
        ])
    }

    #[test]
    fn the_committed_golden_datagrams_are_what_this_codec_writes_and_reads() {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../clients/python/golden.json");
        let want = cases();
        if std::env::var_os("BALLRIG_BLESS").is_some() {
            std::fs::write(&path, serde_json::to_string_pretty(&want).unwrap() + "\n").unwrap();
        }
        let got: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        assert_eq!(
            got,
            want,
            "{} (BALLRIG_BLESS=1 rewrites it)",
            path.display()
        );
        // And they decode back to what they were made from.
        let bytes = |i: usize| -> Vec<u8> {
            let h = want[i]["hex"].as_str().unwrap();
            (0..h.len())
                .step_by(2)
                .map(|k| u8::from_str_radix(&h[k..k + 2], 16).unwrap())
                .collect()
        };
        assert_eq!(Datagram::decode(&bytes(0)).unwrap().seq, 77);
        let p = Prediction::decode(&bytes(3)).unwrap().estimate().unwrap();
        assert_eq!(
            (p.first.unwrap().observed, p.second.unwrap().t),
            (true, 2.4)
        );
        assert!(Prediction::decode(&bytes(4)).unwrap().estimate().is_none());
        assert_eq!(Hello::decode(&bytes(5)).unwrap().name, "ballrig serve");
    }
}
