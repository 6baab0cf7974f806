//! NumPy `.npy` version 1.0 writer for little-endian float32 2-D arrays (`<f4`, C order).
//!
//! Layout: magic `\x93NUMPY`, version 1.0, a u16 header length, an ASCII dict header padded with spaces
//! and a final `\n` so that the data starts on a multiple of 64 bytes, then the raw values.

use std::io::Write;
use std::path::Path;

pub fn npy_bytes_f32(rows: usize, cols: usize, data: &[f32]) -> Vec<u8> {
    assert_eq!(rows * cols, data.len(), "npy shape does not match the data");
    let mut header =
        format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({rows}, {cols}), }}");
    let unpadded = 10 + header.len() + 1;
    header.push_str(&" ".repeat(unpadded.next_multiple_of(64) - unpadded));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + data.len() * 4);
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

pub fn write_npy_f32(path: &Path, rows: usize, cols: usize, data: &[f32]) -> std::io::Result<()> {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    f.write_all(&npy_bytes_f32(rows, cols, data))?;
    f.flush()
}

/// Reads back what [`write_npy_f32`] writes (tests and tools); `None` if it is not such a file.
pub fn read_npy_f32(bytes: &[u8]) -> Option<(usize, usize, Vec<f32>)> {
    if bytes.len() < 10 || &bytes[..8] != b"\x93NUMPY\x01\x00" {
        return None;
    }
    let hlen = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    let header = std::str::from_utf8(bytes.get(10..10 + hlen)?).ok()?;
    if !header.contains("'descr': '<f4'") || !header.contains("'fortran_order': False") {
        return None;
    }
    let shape = header.split("'shape': (").nth(1)?.split(')').next()?;
    let mut dims = shape
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>());
    let rows = dims.next()?.ok()?;
    let cols = dims.next()?.ok()?;
    let data = bytes.get(10 + hlen..)?;
    if data.len() != rows * cols * 4 {
        return None;
    }
    Some((
        rows,
        cols,
        data.chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_is_aligned_and_round_trips() {
        let b = npy_bytes_f32(2, 3, &[0.0, 1.0, 2.0, 3.0, 4.0, 0.5]);
        let hlen = u16::from_le_bytes([b[8], b[9]]) as usize;
        assert_eq!((10 + hlen) % 64, 0);
        assert_eq!(b[10 + hlen - 1], b'\n');
        let (r, c, d) = read_npy_f32(&b).unwrap();
        assert_eq!((r, c), (2, 3));
        assert_eq!(d, vec![0.0, 1.0, 2.0, 3.0, 4.0, 0.5]);
    }
}
