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
//! observed), 6 bounces seen, 7 reserved byte, 8 sequence of the newest
//! detection used (u64), 16 estimate time (f64, s), 24 position, 48
//! velocity, 72 spin (3 x f64 each), 96 first landing (x, y, z, t), 128
//! second landing (x, y, z, t), 160 CRC-32 of bytes 0..160.

pub const DETECTION_SIZE: usize = 72;
pub const POSE_SIZE: usize = 104;
/// The largest datagram of any kind.
pub const MAX_SIZE: usize = POSE_SIZE;
pub const PREDICTION_SIZE: usize = 164;
pub const MAGIC: &[u8; 4] = b"BRGD";
pub const PREDICTION_MAGIC: &[u8; 4] = b"BRGP";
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

impl Prediction {
    pub fn decode(b: &[u8]) -> Result<Prediction, DatagramError> {
        if b.len() < PREDICTION_SIZE {
            return Err(DatagramError::Truncated {
                got: b.len(),
                want: PREDICTION_SIZE,
            });
        }
        if b.len() > PREDICTION_SIZE {
            return Err(DatagramError::Oversized {
                got: b.len(),
                want: PREDICTION_SIZE,
            });
        }
        if &b[0..4] != PREDICTION_MAGIC {
            return Err(DatagramError::WrongMagic(b[0..4].try_into().unwrap()));
        }
        if b[4] != VERSION {
            return Err(DatagramError::Version(b[4]));
        }
        let want = u32::from_le_bytes(b[PREDICTION_SIZE - 4..].try_into().unwrap());
        let got = crc32fast::hash(&b[..PREDICTION_SIZE - 4]);
        if want != got {
            return Err(DatagramError::Checksum { want, got });
        }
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
