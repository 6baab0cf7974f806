//! A bounded walk over a GGUF file's header before any GGUF reader allocates from it.
//!
//! A GGUF header is counts and lengths that a reader turns into allocations: a string length, an
//! array length, a tensor count, tensor dimensions whose product sizes a tensor, and an alignment
//! that the tensor data offset is rounded up to. A corrupt or hostile file can claim 2⁶⁴ of any of
//! them. [`check_header`] reads the header with nothing allocated beyond what the file holds: every
//! length is compared with the bytes that remain before it is used, every tensor's size is computed
//! with checked arithmetic and must end inside the file, the alignment must be a power of two, and
//! nesting is capped. Only a file it accepts is handed to candle's reader, so no count in a file can
//! make the loader abort (the allocator's "memory allocation of N bytes failed") or panic
//! (a zero alignment, an element count that overflows).
//!
//! Layout (GGUF v1–v3, little-endian): magic `GGUF`, version u32, tensor count and metadata count
//! (u32 in v1, u64 after), the metadata (key string, value type u32, value), the tensor infos (name,
//! dimension count u32, dimensions, ggml type u32, offset u64 from the data start), padding to
//! `general.alignment` (default 32), the tensor data.

use std::io::{Read, Seek, SeekFrom};

/// What [`check_header`] learnt: enough to report on the file without reading it again.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HeaderSummary {
    pub version: u32,
    pub tensors: u64,
    pub metadata: u64,
    /// Where the tensor data starts (aligned).
    pub data_start: u64,
    /// The end of the furthest tensor, from the file's start.
    pub data_end: u64,
    /// `general.architecture`, when it is a string.
    pub architecture: Option<String>,
}

/// Largest metadata string accepted (the chat templates that ship are under 20 KiB; vocabulary
/// pieces are a few bytes).
pub const MAX_STRING_BYTES: u64 = 1 << 24;
/// Deepest array nesting accepted (real files nest one level: arrays of strings or numbers).
pub const MAX_DEPTH: usize = 4;
/// Most dimensions a tensor may have (ggml's `GGML_MAX_DIMS`).
pub const MAX_DIMS: u32 = 4;

/// ggml tensor types the loader knows: `(elements per block, bytes per block)`.
pub fn ggml_block(dtype: u32) -> Option<(u64, u64)> {
    Some(match dtype {
        0 => (1, 4),     // F32
        1 => (1, 2),     // F16
        30 => (1, 2),    // BF16
        2 => (32, 18),   // Q4_0
        3 => (32, 20),   // Q4_1
        6 => (32, 22),   // Q5_0
        7 => (32, 24),   // Q5_1
        8 => (32, 34),   // Q8_0
        9 => (32, 36),   // Q8_1
        10 => (256, 84), // Q2_K
        11 => (256, 110),
        12 => (256, 144),
        13 => (256, 176),
        14 => (256, 210),
        15 => (256, 292), // Q8_K
        _ => return None,
    })
}

struct Walker<'r, R> {
    r: &'r mut R,
    pos: u64,
    size: u64,
    wide: bool,
}

impl<R: Read + Seek> Walker<'_, R> {
    fn remaining(&self) -> u64 {
        self.size.saturating_sub(self.pos)
    }

    fn bytes<const N: usize>(&mut self, what: &str) -> Result<[u8; N], String> {
        let mut b = [0u8; N];
        self.r
            .read_exact(&mut b)
            .map_err(|e| format!("{what} at byte {}: {e}", self.pos))?;
        self.pos += N as u64;
        Ok(b)
    }

    fn u32(&mut self, what: &str) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.bytes(what)?))
    }

    fn u64(&mut self, what: &str) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.bytes(what)?))
    }

    /// A count or length: u32 in GGUF v1, u64 after.
    fn length(&mut self, what: &str) -> Result<u64, String> {
        if self.wide {
            self.u64(what)
        } else {
            self.u32(what).map(u64::from)
        }
    }

    fn skip(&mut self, n: u64, what: &str) -> Result<(), String> {
        if n > self.remaining() {
            return Err(format!(
                "{what} at byte {} needs {n} bytes, {} remain",
                self.pos,
                self.remaining()
            ));
        }
        self.pos += n;
        self.r
            .seek(SeekFrom::Start(self.pos))
            .map_err(|e| format!("{what}: {e}"))?;
        Ok(())
    }

    /// A string's bytes when `keep`, else skipped; its length is checked first either way.
    fn string(&mut self, what: &str, keep: bool) -> Result<Option<Vec<u8>>, String> {
        let len = self.length(what)?;
        if len > MAX_STRING_BYTES || len > self.remaining() {
            return Err(format!(
                "{what} at byte {} claims {len} bytes ({} remain, at most {MAX_STRING_BYTES})",
                self.pos,
                self.remaining()
            ));
        }
        if !keep {
            self.skip(len, what)?;
            return Ok(None);
        }
        let mut v = vec![0u8; len as usize];
        self.r
            .read_exact(&mut v)
            .map_err(|e| format!("{what} at byte {}: {e}", self.pos))?;
        self.pos += len;
        Ok(Some(v))
    }

    /// Bytes a value of `ty` takes at least (what an array's length is checked against).
    fn min_size(&self, ty: u32) -> Option<u64> {
        Some(match ty {
            0 | 1 | 7 => 1,
            2 | 3 => 2,
            4..=6 => 4,
            10..=12 => 8,
            8 => 4 + 4 * self.wide as u64,
            9 => 4 + 4 + 4 * self.wide as u64,
            _ => return None,
        })
    }

    /// A metadata value of type `ty`; a string value is returned when `keep`.
    fn value(
        &mut self,
        ty: u32,
        depth: usize,
        what: &str,
        keep: bool,
    ) -> Result<Option<Vec<u8>>, String> {
        let Some(min) = self.min_size(ty) else {
            return Err(format!("{what}: unknown value type {ty}"));
        };
        match ty {
            8 => self.string(what, keep),
            9 => {
                if depth >= MAX_DEPTH {
                    return Err(format!("{what}: arrays nested deeper than {MAX_DEPTH}"));
                }
                let elem = self.u32(what)?;
                let Some(elem_min) = self.min_size(elem) else {
                    return Err(format!("{what}: array of unknown value type {elem}"));
                };
                let len = self.length(what)?;
                if len.saturating_mul(elem_min) > self.remaining() {
                    return Err(format!(
                        "{what}: an array of {len} values at byte {} needs more than the {} bytes that remain",
                        self.pos,
                        self.remaining()
                    ));
                }
                if elem == 7 {
                    for _ in 0..len {
                        self.bool(what)?;
                    }
                } else if elem != 8 && elem != 9 {
                    // Fixed-size values: one bounded skip.
                    self.skip(len * elem_min, what)?;
                } else {
                    for _ in 0..len {
                        self.value(elem, depth + 1, what, false)?;
                    }
                }
                Ok(None)
            }
            7 => self.bool(what).map(|_| None),
            _ => {
                self.skip(min, what)?;
                Ok(None)
            }
        }
    }

    fn bool(&mut self, what: &str) -> Result<bool, String> {
        match self.bytes::<1>(what)?[0] {
            0 => Ok(false),
            1 => Ok(true),
            b => Err(format!("{what}: boolean byte {b} at {}", self.pos - 1)),
        }
    }

    /// An integer value of type `ty` as readers take `general.alignment`: unsigned 8–32 bit, or
    /// signed 8–32 bit when not negative; `None` (the default alignment) for anything else.
    fn alignment(&mut self, ty: u32, what: &str) -> Result<Option<u64>, String> {
        Ok(match ty {
            0 => Some(self.bytes::<1>(what)?[0] as u64),
            1 => Some(self.bytes::<1>(what)?[0] as i8 as i64).and_then(non_negative),
            2 => Some(u16::from_le_bytes(self.bytes(what)?) as u64),
            3 => Some(i16::from_le_bytes(self.bytes(what)?) as i64).and_then(non_negative),
            4 => Some(self.u32(what)? as u64),
            5 => Some(self.u32(what)? as i32 as i64).and_then(non_negative),
            _ => {
                self.value(ty, 0, what, false)?;
                None
            }
        })
    }
}

fn non_negative(v: i64) -> Option<u64> {
    u64::try_from(v).ok()
}

/// Walks the header of the GGUF in `r` (`size` bytes long, read from its start) and checks every
/// count, length, tensor size and the alignment against the file. The reader is left at an
/// unspecified position.
pub fn check_header<R: Read + Seek>(r: &mut R, size: u64) -> Result<HeaderSummary, String> {
    r.seek(SeekFrom::Start(0)).map_err(|e| e.to_string())?;
    let mut w = Walker {
        r,
        pos: 0,
        size,
        wide: true,
    };
    let magic = w.bytes::<4>("the magic")?;
    if &magic != b"GGUF" {
        return Err(format!("not a GGUF file (magic {magic:02x?})"));
    }
    let version = w.u32("the version")?;
    if !(1..=3).contains(&version) {
        return Err(format!("GGUF version {version} (supported: 1 to 3)"));
    }
    w.wide = version >= 2;
    let tensors = w.length("the tensor count")?;
    let metadata = w.length("the metadata count")?;
    // Each metadata entry takes at least a key length, a type and a byte; each tensor info a name
    // length, a dimension count, a type and an offset.
    let prefix = if w.wide { 8 } else { 4 };
    let needed = metadata
        .saturating_mul(prefix + 5)
        .saturating_add(tensors.saturating_mul(prefix + 16));
    if needed > w.remaining() {
        return Err(format!(
            "the header claims {tensors} tensors and {metadata} metadata entries, more than its {} bytes can hold",
            w.remaining()
        ));
    }
    let mut alignment = 32u64;
    let mut architecture = None;
    for i in 0..metadata {
        let key = w
            .string(&format!("metadata key {i}"), true)?
            .unwrap_or_default();
        let key = String::from_utf8_lossy(&key).into_owned();
        let ty = w.u32(&format!("the type of `{key}`"))?;
        let what = format!("metadata `{key}`");
        match (key.as_str(), ty) {
            ("general.alignment", _) => {
                if let Some(a) = w.alignment(ty, &what)? {
                    if !a.is_power_of_two() {
                        return Err(format!("`general.alignment` is {a}, not a power of two"));
                    }
                    alignment = a;
                }
            }
            ("general.architecture", 8) => {
                let v = w.string(&what, true)?.unwrap_or_default();
                architecture = Some(String::from_utf8_lossy(&v).into_owned());
            }
            _ => {
                w.value(ty, 0, &what, false)?;
            }
        }
    }
    let mut infos = Vec::new();
    for i in 0..tensors {
        let name = w
            .string(&format!("tensor name {i}"), true)?
            .unwrap_or_default();
        let name = String::from_utf8_lossy(&name).into_owned();
        let what = format!("tensor `{name}`");
        let dims = w.u32(&what)?;
        if dims > MAX_DIMS {
            return Err(format!("{what} has {dims} dimensions (at most {MAX_DIMS})"));
        }
        let mut elems = 1u64;
        for _ in 0..dims {
            let d = w.length(&what)?;
            elems = elems
                .checked_mul(d)
                .ok_or_else(|| format!("{what}: its element count overflows"))?;
        }
        let dtype = w.u32(&what)?;
        let (block, bytes) =
            ggml_block(dtype).ok_or_else(|| format!("{what} has unknown ggml type {dtype}"))?;
        if !elems.is_multiple_of(block) {
            return Err(format!(
                "{what}: {elems} elements are not whole blocks of {block}"
            ));
        }
        let offset = w.u64(&what)?;
        let len = (elems / block)
            .checked_mul(bytes)
            .ok_or_else(|| format!("{what}: its byte size overflows"))?;
        infos.push((what, offset, len));
    }
    let data_start = w.pos.div_ceil(alignment).saturating_mul(alignment);
    let mut data_end = data_start;
    for (what, offset, len) in infos {
        let end = data_start
            .checked_add(offset)
            .and_then(|s| s.checked_add(len))
            .filter(|&e| e <= size)
            .ok_or_else(|| {
                format!(
                    "{what} ({len} bytes at data offset {offset}) ends past the file's {size} bytes"
                )
            })?;
        data_end = data_end.max(end);
    }
    Ok(HeaderSummary {
        version,
        tensors,
        metadata,
        data_start,
        data_end,
        architecture,
    })
}

/// [`check_header`] on a file; the error names it.
pub fn check_file(f: &mut std::fs::File, path: &std::path::Path) -> Result<HeaderSummary, String> {
    let size = f
        .metadata()
        .map_err(|e| format!("{}: {e}", path.display()))?
        .len();
    let mut r = std::io::BufReader::new(&mut *f);
    let summary = check_header(&mut r, size)?;
    drop(r);
    f.seek(SeekFrom::Start(0)).map_err(|e| e.to_string())?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Cursor;

    /// A v3 header: `kv` metadata entries (key, type, value bytes), then `tensors` (name, dims,
    /// type, offset), padded to 32, then `data` bytes.
    fn file(
        kv: &[(&str, u32, Vec<u8>)],
        tensors: &[(&str, &[u64], u32, u64)],
        data: usize,
    ) -> Vec<u8> {
        let mut b = b"GGUF".to_vec();
        b.extend(3u32.to_le_bytes());
        b.extend((tensors.len() as u64).to_le_bytes());
        b.extend((kv.len() as u64).to_le_bytes());
        let s = |b: &mut Vec<u8>, s: &str| {
            b.extend((s.len() as u64).to_le_bytes());
            b.extend(s.as_bytes());
        };
        for (k, ty, v) in kv {
            s(&mut b, k);
            b.extend(ty.to_le_bytes());
            b.extend(v);
        }
        for (name, dims, ty, off) in tensors {
            s(&mut b, name);
            b.extend((dims.len() as u32).to_le_bytes());
            for d in *dims {
                b.extend(d.to_le_bytes());
            }
            b.extend(ty.to_le_bytes());
            b.extend(off.to_le_bytes());
        }
        b.resize(b.len().div_ceil(32) * 32 + data, 0);
        b
    }

    fn check(b: &[u8]) -> Result<HeaderSummary, String> {
        check_header(&mut Cursor::new(b), b.len() as u64)
    }

    fn string_value(s: &str) -> Vec<u8> {
        let mut v = (s.len() as u64).to_le_bytes().to_vec();
        v.extend(s.as_bytes());
        v
    }

    #[test]
    fn a_well_formed_header_is_summarised() {
        let b = file(
            &[
                ("general.architecture", 8, string_value("llama")),
                ("llama.block_count", 4, 2u32.to_le_bytes().to_vec()),
            ],
            &[("w", &[32, 2], 8, 0), ("n", &[4], 0, 68)],
            68 + 16,
        );
        let s = check(&b).unwrap();
        assert_eq!(s.architecture.as_deref(), Some("llama"));
        assert_eq!((s.tensors, s.metadata, s.version), (2, 2, 3));
        assert_eq!(s.data_end, b.len() as u64);
    }

    #[test]
    fn counts_lengths_and_sizes_beyond_the_file_are_refused() {
        let huge_string = {
            let mut v = (u64::MAX / 2).to_le_bytes().to_vec();
            v.extend(b"x");
            v
        };
        let huge_array = {
            let mut v = 4u32.to_le_bytes().to_vec();
            v.extend((1u64 << 60).to_le_bytes());
            v
        };
        let cases: Vec<(Vec<u8>, &str)> = vec![
            (file(&[("k", 8, huge_string)], &[], 0), "claims"),
            (file(&[("k", 9, huge_array)], &[], 0), "array of"),
            (
                file(&[], &[("w", &[1 << 30, 1 << 20], 0, 0)], 0),
                "ends past",
            ),
            (file(&[], &[("w", &[u64::MAX, 3], 0, 0)], 0), "overflows"),
            (file(&[], &[("w", &[33], 8, 0)], 64), "whole blocks"),
            (file(&[], &[("w", &[4], 77, 0)], 64), "unknown ggml type"),
            (
                file(
                    &[("general.alignment", 4, 0u32.to_le_bytes().to_vec())],
                    &[],
                    0,
                ),
                "power of two",
            ),
            (file(&[], &[("w", &[4], 0, u64::MAX - 8)], 64), "ends past"),
            (file(&[("k", 99, vec![0; 8])], &[], 0), "unknown value type"),
            // A zero alignment in any integer type (readers round the data offset up to it).
            (
                file(&[("general.alignment", 0, vec![0])], &[], 0),
                "power of two",
            ),
            (
                file(
                    &[("general.alignment", 2, 24u16.to_le_bytes().to_vec())],
                    &[],
                    0,
                ),
                "power of two",
            ),
            (file(&[("k", 7, vec![2])], &[], 0), "boolean"),
        ];
        for (b, want) in cases {
            let e = check(&b).unwrap_err();
            assert!(e.contains(want), "{e:?} should say {want:?}");
        }
        // Counts in the fixed part that the file cannot hold.
        let mut b = file(&[], &[], 0);
        b[8..16].copy_from_slice(&(1u64 << 62).to_le_bytes());
        assert!(check(&b).unwrap_err().contains("more than its"));
        // Nesting.
        let mut nested = Vec::new();
        for _ in 0..=MAX_DEPTH {
            nested.extend(9u32.to_le_bytes());
            nested.extend(1u64.to_le_bytes());
        }
        nested.extend(4u32.to_le_bytes());
        nested.extend(0u64.to_le_bytes());
        let mut v = 9u32.to_le_bytes().to_vec();
        v.extend(1u64.to_le_bytes());
        v.extend(nested);
        let e = check(&file(&[("k", 9, v)], &[], 64)).unwrap_err();
        assert!(e.contains("nested"), "{e}");
    }

    #[test]
    fn every_truncation_of_a_good_header_is_an_error_not_a_panic() {
        let b = file(
            &[
                ("general.architecture", 8, string_value("gemma3")),
                ("general.alignment", 4, 32u32.to_le_bytes().to_vec()),
            ],
            &[("w", &[32], 8, 0)],
            34,
        );
        assert!(check(&b).is_ok());
        for n in 0..b.len() {
            assert!(check(&b[..n]).is_err(), "a file cut at {n} bytes passed");
        }
    }
}
