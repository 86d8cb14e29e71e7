//! Little-endian CDR (XCDR1, as ROS 2 writes it): the 4-byte encapsulation
//! header `00 01 00 00`, then fields aligned to their own size relative to
//! the byte after that header.

use thiserror::Error;

/// Encapsulation header of little-endian plain CDR.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Why a CDR payload did not decode.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum CdrError {
    #[error("payload of {0} bytes is shorter than the 4-byte encapsulation header")]
    NoHeader(usize),
    #[error("encapsulation {0:02x} {1:02x}: expected little-endian CDR (00 01)")]
    Encapsulation(u8, u8),
    #[error("truncated: field `{field}` needs {need} bytes at offset {offset}, {have} left")]
    Truncated {
        field: &'static str,
        offset: usize,
        need: usize,
        have: usize,
    },
    #[error("field `{field}`: string is not NUL-terminated UTF-8")]
    BadString { field: &'static str },
    #[error("field `{field}`: sequence of {len} elements is longer than the payload")]
    BadLength { field: &'static str, len: usize },
    #[error("field `{field}`: {detail}")]
    Invalid { field: &'static str, detail: String },
}

/// Builds a CDR payload.
#[derive(Default)]
pub struct CdrWriter {
    buf: Vec<u8>,
}

impl CdrWriter {
    pub fn new() -> Self {
        let mut buf = Vec::with_capacity(128);
        buf.extend_from_slice(&CDR_LE_HEADER);
        Self { buf }
    }

    fn align(&mut self, n: usize) {
        let pos = self.buf.len() - 4;
        let pad = (n - pos % n) % n;
        self.buf.resize(self.buf.len() + pad, 0);
    }

    pub fn u8(&mut self, x: u8) {
        self.buf.push(x);
    }
    pub fn bool(&mut self, x: bool) {
        self.buf.push(x as u8);
    }
    pub fn u32(&mut self, x: u32) {
        self.align(4);
        self.buf.extend_from_slice(&x.to_le_bytes());
    }
    pub fn i32(&mut self, x: i32) {
        self.align(4);
        self.buf.extend_from_slice(&x.to_le_bytes());
    }
    pub fn f32(&mut self, x: f32) {
        self.align(4);
        self.buf.extend_from_slice(&x.to_le_bytes());
    }
    pub fn f64(&mut self, x: f64) {
        self.align(8);
        self.buf.extend_from_slice(&x.to_le_bytes());
    }
    pub fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }
    pub fn f64_array(&mut self, xs: &[f64]) {
        for &x in xs {
            self.f64(x);
        }
    }
    pub fn f64_seq(&mut self, xs: &[f64]) {
        self.u32(xs.len() as u32);
        self.f64_array(xs);
    }
    pub fn f32_seq(&mut self, xs: &[f32]) {
        self.u32(xs.len() as u32);
        for &x in xs {
            self.f32(x);
        }
    }
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}

/// Reads a CDR payload; every getter names its field for the error.
pub struct CdrReader<'a> {
    body: &'a [u8],
    pos: usize,
}

impl<'a> CdrReader<'a> {
    pub fn new(payload: &'a [u8]) -> Result<Self, CdrError> {
        if payload.len() < 4 {
            return Err(CdrError::NoHeader(payload.len()));
        }
        if payload[0] != 0 || payload[1] != 1 {
            return Err(CdrError::Encapsulation(payload[0], payload[1]));
        }
        Ok(Self {
            body: &payload[4..],
            pos: 0,
        })
    }

    fn take(&mut self, n: usize, align: usize, field: &'static str) -> Result<&'a [u8], CdrError> {
        let start = self.pos.div_ceil(align) * align;
        let have = self.body.len().saturating_sub(start);
        if have < n {
            return Err(CdrError::Truncated {
                field,
                offset: start + 4,
                need: n,
                have,
            });
        }
        self.pos = start + n;
        Ok(&self.body[start..start + n])
    }

    pub fn u8(&mut self, f: &'static str) -> Result<u8, CdrError> {
        Ok(self.take(1, 1, f)?[0])
    }
    pub fn bool(&mut self, f: &'static str) -> Result<bool, CdrError> {
        Ok(self.u8(f)? != 0)
    }
    pub fn u32(&mut self, f: &'static str) -> Result<u32, CdrError> {
        Ok(u32::from_le_bytes(self.take(4, 4, f)?.try_into().unwrap()))
    }
    pub fn i32(&mut self, f: &'static str) -> Result<i32, CdrError> {
        Ok(i32::from_le_bytes(self.take(4, 4, f)?.try_into().unwrap()))
    }
    pub fn f32(&mut self, f: &'static str) -> Result<f32, CdrError> {
        Ok(f32::from_le_bytes(self.take(4, 4, f)?.try_into().unwrap()))
    }
    pub fn f64(&mut self, f: &'static str) -> Result<f64, CdrError> {
        Ok(f64::from_le_bytes(self.take(8, 8, f)?.try_into().unwrap()))
    }
    /// A string, borrowed from the payload (no allocation).
    pub fn str(&mut self, f: &'static str) -> Result<&'a str, CdrError> {
        let len = self.u32(f)? as usize;
        if len == 0 {
            // Some writers emit length 0 for an empty string.
            return Ok("");
        }
        if len > self.body.len() {
            return Err(CdrError::BadLength { field: f, len });
        }
        let bytes = self.take(len, 1, f)?;
        match bytes.split_last() {
            Some((0, s)) => std::str::from_utf8(s).map_err(|_| CdrError::BadString { field: f }),
            _ => Err(CdrError::BadString { field: f }),
        }
    }
    pub fn string(&mut self, f: &'static str) -> Result<String, CdrError> {
        self.str(f).map(str::to_owned)
    }
    fn seq_len(&mut self, f: &'static str, elem: usize) -> Result<usize, CdrError> {
        let len = self.u32(f)? as usize;
        if len.saturating_mul(elem) > self.body.len() {
            return Err(CdrError::BadLength { field: f, len });
        }
        Ok(len)
    }
    pub fn f64_array<const N: usize>(&mut self, f: &'static str) -> Result<[f64; N], CdrError> {
        let mut out = [0.0; N];
        for x in &mut out {
            *x = self.f64(f)?;
        }
        Ok(out)
    }
    pub fn f64_seq(&mut self, f: &'static str) -> Result<Vec<f64>, CdrError> {
        let n = self.seq_len(f, 8)?;
        (0..n).map(|_| self.f64(f)).collect()
    }
    pub fn f32_seq(&mut self, f: &'static str) -> Result<Vec<f32>, CdrError> {
        let n = self.seq_len(f, 4)?;
        (0..n).map(|_| self.f32(f)).collect()
    }
    /// Length of a sequence of structs, checked against a minimum element size.
    pub fn struct_seq_len(&mut self, f: &'static str, min_elem: usize) -> Result<usize, CdrError> {
        self.seq_len(f, min_elem)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alignment_is_relative_to_the_body() {
        let mut w = CdrWriter::new();
        w.u8(7);
        w.f64(1.5);
        w.string("ab");
        w.f32(2.0);
        let b = w.finish();
        // header 4, u8 at 4, pad to 8 after header -> f64 at 4+8
        assert_eq!(&b[..4], &CDR_LE_HEADER);
        assert_eq!(b[4], 7);
        assert_eq!(f64::from_le_bytes(b[12..20].try_into().unwrap()), 1.5);
        let mut r = CdrReader::new(&b).unwrap();
        assert_eq!(r.u8("a").unwrap(), 7);
        assert_eq!(r.f64("b").unwrap(), 1.5);
        assert_eq!(r.str("c").unwrap(), "ab");
        assert_eq!(r.f32("d").unwrap(), 2.0);
        assert!(matches!(
            r.u32("e"),
            Err(CdrError::Truncated { field: "e", .. })
        ));
    }

    #[test]
    fn rejects_big_endian_and_bad_lengths() {
        assert!(matches!(
            CdrReader::new(&[0, 0, 0, 0]),
            Err(CdrError::Encapsulation(0, 0))
        ));
        let mut w = CdrWriter::new();
        w.u32(1_000_000);
        let b = w.finish();
        let mut r = CdrReader::new(&b).unwrap();
        assert!(matches!(r.f64_seq("d"), Err(CdrError::BadLength { .. })));
    }
}
