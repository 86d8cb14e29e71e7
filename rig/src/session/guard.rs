//! Allocation guards: records whose lengths claim more than they hold, or
//! more than the file could, are refused before mcap allocates for them.

/// Whether every length-prefixed string, map and array inside a record fits
/// in the record (MCAP's record layouts). The mcap crate allocates
/// a string's claimed length before reading it, so a damaged length made
/// it allocate 3.8 GB (found by fuzzing); such records are refused here.
pub fn record_fits(opcode: u8, data: &[u8]) -> bool {
    struct Cur<'a>(&'a [u8]);
    impl Cur<'_> {
        fn skip(&mut self, n: usize) -> Option<()> {
            self.0 = self.0.get(n..)?;
            Some(())
        }
        fn u32(&mut self) -> Option<usize> {
            let v = u32::from_le_bytes(self.0.get(..4)?.try_into().ok()?);
            self.0 = &self.0[4..];
            Some(v as usize)
        }
        /// u32-prefixed bytes (a string, or an array given in bytes).
        fn string(&mut self) -> Option<()> {
            let n = self.u32()?;
            self.skip(n)
        }
        /// u64-prefixed bytes.
        fn u64_bytes(&mut self) -> Option<()> {
            let n = u64::from_le_bytes(self.0.get(..8)?.try_into().ok()?);
            self.0 = &self.0[8..];
            self.skip(usize::try_from(n).ok()?)
        }
        fn map(&mut self) -> Option<()> {
            let n = self.u32()?;
            let mut inner = Cur(self.0.get(..n)?);
            while !inner.0.is_empty() {
                inner.string()?;
                inner.string()?;
            }
            self.skip(n)
        }
    }
    let mut c = Cur(data);
    let ok = match opcode {
        // Header: profile, library.
        0x01 => c.string().and_then(|_| c.string()),
        // Schema: id, name, encoding, data (u32-prefixed bytes).
        0x03 => c
            .skip(2)
            .and_then(|_| c.string())
            .and_then(|_| c.string())
            .and_then(|_| c.string()),
        // Channel: id, schema id, topic, encoding, metadata.
        0x04 => c
            .skip(4)
            .and_then(|_| c.string())
            .and_then(|_| c.string())
            .and_then(|_| c.map()),
        // Chunk: times, uncompressed size, crc, compression, records (u64).
        0x06 => c
            .skip(28)
            .and_then(|_| c.string())
            .and_then(|_| c.u64_bytes()),
        // MessageIndex: channel, records (u32-prefixed array).
        0x07 => c.skip(2).and_then(|_| c.string()),
        // ChunkIndex: times, offset, length, message index offsets (u32-
        // prefixed), message index length, compression, sizes.
        0x08 => c
            .skip(32)
            .and_then(|_| c.string())
            .and_then(|_| c.skip(8))
            .and_then(|_| c.string())
            .and_then(|_| c.skip(16)),
        // Attachment: times, name, media type, data (u64), crc.
        0x09 => c
            .skip(16)
            .and_then(|_| c.string())
            .and_then(|_| c.string())
            .and_then(|_| c.u64_bytes()),
        // AttachmentIndex: offset, length, times, size, name, media type.
        0x0A => c.skip(40).and_then(|_| c.string()).and_then(|_| c.string()),
        // Statistics: counts and times, channel message counts (u32-prefixed).
        0x0B => c.skip(42).and_then(|_| c.string()),
        // Metadata: name, metadata.
        0x0C => c.string().and_then(|_| c.map()),
        // MetadataIndex: offset, length, name.
        0x0D => c.skip(16).and_then(|_| c.string()),
        _ => Some(()),
    };
    ok.is_some()
}

/// The largest record (or decompressed chunk) the reader accepts from a
/// file of `file_len` bytes: a damaged length field must not make it
/// allocate what it claims (found by fuzzing: 3.8 GB), and a valid file
/// must not be refused for a large chunk or attachment. A record is never
/// longer than its file, and a chunk decompresses to at most 16 times the
/// file (sessions compress 2-5x); below 64 MiB every claim is allowed.
pub fn record_limit(file_len: u64) -> usize {
    const FLOOR: u64 = 64 << 20;
    usize::try_from(file_len.saturating_mul(16).max(FLOOR)).unwrap_or(usize::MAX)
}

#[cfg(test)]
mod fits_tests {
    use super::record_fits;

    fn string(s: &[u8]) -> Vec<u8> {
        let mut v = (s.len() as u32).to_le_bytes().to_vec();
        v.extend_from_slice(s);
        v
    }

    #[test]
    fn a_string_longer_than_its_record_is_refused() {
        let mut meta = string(b"ballrig.session");
        let mut map = string(b"k");
        map.extend(string(b"v"));
        meta.extend((map.len() as u32).to_le_bytes());
        meta.extend(&map);
        assert!(record_fits(0x0C, &meta));
        let mut bad = meta.clone();
        bad[0..4].copy_from_slice(&0xE220_0000u32.to_le_bytes());
        assert!(!record_fits(0x0C, &bad));
        let mut cut = meta.clone();
        cut.truncate(meta.len() - 1);
        assert!(!record_fits(0x0C, &cut));
        // Opcodes without strings are not looked into.
        assert!(record_fits(0x05, &[1, 2, 3]));
    }
}

#[cfg(test)]
mod fits_index_tests {
    use super::record_fits;

    #[test]
    fn chunk_index_and_statistics_are_checked_too() {
        // ChunkIndex: 4 x u64, empty offsets map, u64, "zstd", 2 x u64.
        let mut ci = vec![0u8; 32];
        ci.extend(0u32.to_le_bytes());
        ci.extend([0u8; 8]);
        ci.extend(4u32.to_le_bytes());
        ci.extend(b"zstd");
        ci.extend([0u8; 16]);
        assert!(record_fits(0x08, &ci));
        let mut bad = ci.clone();
        bad[44..48].copy_from_slice(&0x8E8A_0000u32.to_le_bytes());
        assert!(!record_fits(0x08, &bad));
        // Statistics: 42 bytes of counts and times, an empty map.
        let mut st = vec![0u8; 42];
        st.extend(0u32.to_le_bytes());
        assert!(record_fits(0x0B, &st));
        st[42] = 9;
        assert!(!record_fits(0x0B, &st));
    }
}
