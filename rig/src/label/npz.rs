//! A minimal NPZ writer: a zip archive (stored, no compression) of `.npy`
//! arrays, which `numpy.load` reads directly. Only what the dataset needs:
//! little-endian f32 and i32 arrays of any shape.

use std::io::Write;

/// One array: name (without `.npy`), shape, data.
pub enum Array<'a> {
    F32(&'a str, Vec<usize>, &'a [f32]),
    I32(&'a str, Vec<usize>, &'a [i32]),
}

fn npy(descr: &str, shape: &[usize], data: &[u8]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape = match dims.len() {
        1 => format!("({},)", dims[0]),
        _ => format!("({})", dims.join(", ")),
    };
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    // Magic (6) + version (2) + length (2) + header + '\n', a multiple of 64.
    let unpadded = 10 + header.len() + 1;
    header.push_str(&" ".repeat((64 - unpadded % 64) % 64));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + data.len());
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(data);
    out
}

fn bytes_f32(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}
fn bytes_i32(v: &[i32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Writes the arrays as an NPZ to `w`.
pub fn write(mut w: impl Write, arrays: &[Array]) -> std::io::Result<()> {
    let mut central = Vec::new();
    let mut offset = 0u32;
    let mut entries = 0u16;
    for a in arrays {
        let (name, body) = match a {
            Array::F32(n, s, d) => {
                assert_eq!(s.iter().product::<usize>(), d.len(), "{n}: shape");
                (n, npy("<f4", s, &bytes_f32(d)))
            }
            Array::I32(n, s, d) => {
                assert_eq!(s.iter().product::<usize>(), d.len(), "{n}: shape");
                (n, npy("<i4", s, &bytes_i32(d)))
            }
        };
        let fname = format!("{name}.npy");
        let crc = crc32fast::hash(&body);
        let size = u32::try_from(body.len()).expect("arrays under 4 GiB");
        // Local file header: stored, no data descriptor, DOS time 1980-01-01.
        let mut local = Vec::new();
        local.extend_from_slice(&0x0403_4b50u32.to_le_bytes());
        local.extend_from_slice(&[20, 0, 0, 0, 0, 0, 0, 0, 0x21, 0]);
        local.extend_from_slice(&crc.to_le_bytes());
        local.extend_from_slice(&size.to_le_bytes());
        local.extend_from_slice(&size.to_le_bytes());
        local.extend_from_slice(&(fname.len() as u16).to_le_bytes());
        local.extend_from_slice(&0u16.to_le_bytes());
        local.extend_from_slice(fname.as_bytes());
        w.write_all(&local)?;
        w.write_all(&body)?;
        central.extend_from_slice(&0x0201_4b50u32.to_le_bytes());
        central.extend_from_slice(&[20, 0, 20, 0, 0, 0, 0, 0, 0, 0, 0x21, 0]);
        central.extend_from_slice(&crc.to_le_bytes());
        central.extend_from_slice(&size.to_le_bytes());
        central.extend_from_slice(&size.to_le_bytes());
        central.extend_from_slice(&(fname.len() as u16).to_le_bytes());
        central.extend_from_slice(&[0; 12]); // extra, comment, disk, attrs
        central.extend_from_slice(&offset.to_le_bytes());
        central.extend_from_slice(fname.as_bytes());
        offset += (local.len() + body.len()) as u32;
        entries += 1;
    }
    w.write_all(&central)?;
    let mut end = Vec::new();
    end.extend_from_slice(&0x0605_4b50u32.to_le_bytes());
    end.extend_from_slice(&[0; 4]);
    end.extend_from_slice(&entries.to_le_bytes());
    end.extend_from_slice(&entries.to_le_bytes());
    end.extend_from_slice(&(central.len() as u32).to_le_bytes());
    end.extend_from_slice(&offset.to_le_bytes());
    end.extend_from_slice(&0u16.to_le_bytes());
    w.write_all(&end)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_headers_are_64_byte_aligned_and_shapes_spelled_as_numpy_does() {
        let a = npy("<f4", &[3], &[0; 12]);
        let hlen = u16::from_le_bytes([a[8], a[9]]) as usize;
        assert_eq!((10 + hlen) % 64, 0);
        let h = std::str::from_utf8(&a[10..10 + hlen]).unwrap();
        assert!(h.contains("'shape': (3,)"), "{h}");
        let b = npy("<i4", &[2, 6, 100], &[]);
        let hlen = u16::from_le_bytes([b[8], b[9]]) as usize;
        assert!(std::str::from_utf8(&b[10..10 + hlen])
            .unwrap()
            .contains("(2, 6, 100)"));
    }

    #[test]
    fn the_archive_lists_every_array() {
        let mut out = Vec::new();
        write(
            &mut out,
            &[
                Array::F32("x", vec![2, 2], &[1.0, 2.0, 3.0, 4.0]),
                Array::I32("id", vec![2], &[7, 8]),
            ],
        )
        .unwrap();
        // End of central directory: two entries.
        let end = &out[out.len() - 22..];
        assert_eq!(&end[..4], &0x0605_4b50u32.to_le_bytes());
        assert_eq!(u16::from_le_bytes([end[10], end[11]]), 2);
    }
}
