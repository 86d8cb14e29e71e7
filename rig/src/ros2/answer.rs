//! `ballrig_msgs/LandingAnswer` (session-format.md): what a tracker under
//! test publishes over ROS 2 after each detection it used. Its header names
//! that detection (stamp and frame_id as received); the rig turns it into
//! the UDP contract's prediction once it knows which detection that is.

use crate::datagram::{Prediction, NO_TRACK};
use crate::session::cdr::{CdrError, CdrReader, CdrWriter};
use crate::session::msgs::{Header, RosEncode, RosMessage};
use ballrig_timing::time::NS_PER_S;

#[derive(Clone, Debug, Default, PartialEq)]
pub struct LandingAnswer {
    pub header: Header,
    /// As the prediction datagram's: 1 first known, 2 first observed, 4
    /// second known, 8 second observed, 16 no track.
    pub flags: u8,
    pub bounces_seen: u8,
    /// The state's time, ns on the session's stamps' axis.
    pub estimate_stamp_ns: i64,
    pub position: [f64; 3],
    pub velocity: [f64; 3],
    pub spin: [f64; 3],
    pub first_landing: [f64; 3],
    pub first_landing_stamp_ns: i64,
    pub second_landing: [f64; 3],
    pub second_landing_stamp_ns: i64,
}

fn put_time(w: &mut CdrWriter, ns: i64) {
    w.i32(ns.div_euclid(NS_PER_S) as i32);
    w.u32(ns.rem_euclid(NS_PER_S) as u32);
}

fn get_time(r: &mut CdrReader, sec: &'static str, nsec: &'static str) -> Result<i64, CdrError> {
    let s = r.i32(sec)? as i64;
    let n = r.u32(nsec)? as i64;
    if n >= NS_PER_S {
        return Err(CdrError::Invalid {
            field: nsec,
            detail: format!("{n} is not below 1e9"),
        });
    }
    Ok(s * NS_PER_S + n)
}

impl RosEncode for LandingAnswer {
    const TYPE: &'static str = "ballrig_msgs/msg/LandingAnswer";
    fn encode(&self, w: &mut CdrWriter) {
        self.header.encode(w);
        w.u8(self.flags);
        w.u8(self.bounces_seen);
        put_time(w, self.estimate_stamp_ns);
        for v in [&self.position, &self.velocity, &self.spin] {
            w.f64_array(v);
        }
        w.f64_array(&self.first_landing);
        put_time(w, self.first_landing_stamp_ns);
        w.f64_array(&self.second_landing);
        put_time(w, self.second_landing_stamp_ns);
    }
}

impl RosMessage for LandingAnswer {
    fn decode(r: &mut CdrReader) -> Result<Self, CdrError> {
        Ok(Self {
            header: Header::decode(r)?,
            flags: r.u8("flags")?,
            bounces_seen: r.u8("bounces_seen")?,
            estimate_stamp_ns: get_time(r, "estimate_stamp.sec", "estimate_stamp.nanosec")?,
            position: r.f64_array("position")?,
            velocity: r.f64_array("velocity")?,
            spin: r.f64_array("spin")?,
            first_landing: r.f64_array("first_landing")?,
            first_landing_stamp_ns: get_time(
                r,
                "first_landing_stamp.sec",
                "first_landing_stamp.nanosec",
            )?,
            second_landing: r.f64_array("second_landing")?,
            second_landing_stamp_ns: get_time(
                r,
                "second_landing_stamp.sec",
                "second_landing_stamp.nanosec",
            )?,
        })
    }
}

impl LandingAnswer {
    /// The UDP contract's prediction about detection `seq`, times made
    /// session seconds by subtracting `epoch_ns`.
    pub fn prediction(&self, seq: u64, epoch_ns: i64) -> Prediction {
        let s = |ns: i64| (ns - epoch_ns) as f64 / NS_PER_S as f64;
        let landing = |p: &[f64; 3], ns: i64, known: u8| {
            if self.flags & known != 0 {
                [p[0], p[1], p[2], s(ns)]
            } else {
                [0.0; 4]
            }
        };
        Prediction {
            seq,
            flags: self.flags,
            bounces: self.bounces_seen,
            t: if self.flags & NO_TRACK != 0 {
                0.0
            } else {
                s(self.estimate_stamp_ns)
            },
            p: self.position,
            v: self.velocity,
            w: self.spin,
            first: landing(&self.first_landing, self.first_landing_stamp_ns, 1),
            second: landing(&self.second_landing, self.second_landing_stamp_ns, 4),
        }
    }

    /// The answer stating `p` about the detection whose header is `header`
    /// (the inverse of [`Self::prediction`]).
    pub fn from_prediction(p: &Prediction, header: Header, epoch_ns: i64) -> Self {
        let ns = |t: f64| epoch_ns + (t * NS_PER_S as f64).round() as i64;
        Self {
            header,
            flags: p.flags,
            bounces_seen: p.bounces,
            estimate_stamp_ns: ns(p.t),
            position: p.p,
            velocity: p.v,
            spin: p.w,
            first_landing: [p.first[0], p.first[1], p.first[2]],
            first_landing_stamp_ns: ns(p.first[3]),
            second_landing: [p.second[0], p.second[1], p.second[2]],
            second_landing_stamp_ns: ns(p.second[3]),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_answer_round_trips_through_cdr_and_a_truncated_one_names_its_field() {
        let a = LandingAnswer {
            header: Header::new(1_700_000_000_123_456_789, "camera_4"),
            flags: 1 | 4,
            bounces_seen: 1,
            estimate_stamp_ns: 1_700_000_000_100_000_000,
            position: [0.5, 3.0, 1.2],
            velocity: [0.1, -20.0, 2.0],
            spin: [-100.0, 0.0, 5.0],
            first_landing: [0.2, -8.0, 0.0],
            first_landing_stamp_ns: 1_700_000_000_700_000_000,
            second_landing: [0.3, -14.0, 0.0],
            second_landing_stamp_ns: 1_700_000_001_500_000_000,
        };
        let cdr = a.to_cdr();
        assert_eq!(LandingAnswer::from_cdr(&cdr).unwrap(), a);
        let e = LandingAnswer::from_cdr(&cdr[..cdr.len() - 3]).unwrap_err();
        assert!(e.to_string().contains("second_landing_stamp"), "{e}");
        let p = a.prediction(42, 1_700_000_000_000_000_000);
        assert_eq!(p.seq, 42);
        assert!((p.first[3] - 0.7).abs() < 1e-9 && (p.second[1] + 14.0).abs() < 1e-12);
        let back = LandingAnswer::from_prediction(&p, a.header.clone(), 1_700_000_000_000_000_000);
        assert_eq!(back, a);
    }
}
