//! Network duplicates: the same datagram delivered twice.

use ballrig_timing::time::SessionTime;

/// Remembers recent frames per camera to drop duplicated datagrams.
pub struct Dedup {
    recent: Vec<[u64; 8]>,
    next: Vec<usize>,
}

impl Default for Dedup {
    fn default() -> Self {
        Self {
            recent: vec![[u64::MAX; 8]; 256],
            next: vec![0; 256],
        }
    }
}

impl Dedup {
    /// A datagram seen before: same camera, frame, stamp and pixel (a frame
    /// may carry several candidates, which are not duplicates).
    pub fn seen(&mut self, camera: u8, frame: u32, stamp: SessionTime, u: f64, v: f64) -> bool {
        let key = ((frame as u64) << 32)
            ^ (stamp.ns() as u64).rotate_left(17)
            ^ u.to_bits()
            ^ v.to_bits().rotate_left(29);
        let c = camera as usize;
        if self.recent[c].contains(&key) {
            return true;
        }
        self.recent[c][self.next[c]] = key;
        self.next[c] = (self.next[c] + 1) % 8;
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_repeat_is_seen_and_another_candidate_of_the_frame_is_not() {
        let mut d = Dedup::default();
        let t = SessionTime(100);
        assert!(!d.seen(1, 7, t, 10.0, 20.0));
        assert!(d.seen(1, 7, t, 10.0, 20.0));
        assert!(!d.seen(1, 7, t, 11.0, 20.0));
        assert!(!d.seen(2, 7, t, 10.0, 20.0));
    }
}
