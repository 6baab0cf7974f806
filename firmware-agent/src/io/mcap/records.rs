//! MCAP records read one at a time with every length in them checked before the mcap crate sees
//! them.
//!
//! A record is an opcode (u8), a body length (u64) and the body. The mcap crate parses bodies with
//! binrw, which reserves a string's claimed length (a u32: up to 4 GiB) before reading it, and
//! slices an attachment's body by its claimed lengths (a panic when they do not fit). A flipped
//! bit in one length therefore aborts the process or panics it, whatever the file's size
//! (fuzzing found both). [`Records`] walks the records itself and checks, per record type, that
//! every string, map and data length fits in the rest of the body ([`check_body`]); only then is
//! the body handed to [`mcap::parse_record`].

use mcap::records::{op, Record};

/// The MCAP file magic (start and end of a file).
pub const MAGIC: &[u8] = mcap::MAGIC;

/// The records of `buf` from `pos` on: each one parsed, or the reason the walk stops (a length
/// past the end, a body whose lengths do not fit, a parse error). Nothing after an error is read:
/// a bad record length leaves no way to find the next record.
pub struct Records<'a> {
    buf: &'a [u8],
    pos: usize,
    /// Set when the walk stopped; the next call reports `first_error` if there is one.
    failed: bool,
    first_error: Option<String>,
}

impl<'a> Records<'a> {
    /// The records of a whole file (after its magic; a wrong magic is the first error).
    pub fn file(buf: &'a [u8]) -> Self {
        if !buf.starts_with(MAGIC) {
            return Records {
                buf,
                pos: 0,
                failed: true,
                first_error: Some("not an MCAP file (no magic at its start)".into()),
            };
        }
        Records {
            pos: MAGIC.len(),
            ..Self::content(buf)
        }
    }

    /// The records of a chunk's decompressed content (no magic).
    pub fn content(buf: &'a [u8]) -> Self {
        Records {
            buf,
            pos: 0,
            failed: false,
            first_error: None,
        }
    }

    /// Byte offset of the next record.
    pub fn position(&self) -> usize {
        self.pos
    }
}

impl<'a> Iterator for Records<'a> {
    type Item = Result<Record<'a>, String>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return self.first_error.take().map(Err);
        }
        let rest = &self.buf[self.pos..];
        if rest.is_empty() {
            return None;
        }
        let at = self.pos;
        let fail = |this: &mut Self, why: String| {
            this.failed = true;
            Some(Err(format!("record at byte {at}: {why}")))
        };
        if rest.len() < 9 {
            return fail(
                self,
                format!("{} bytes left, a record header is 9", rest.len()),
            );
        }
        let op = rest[0];
        let len = u64::from_le_bytes(rest[1..9].try_into().expect("8 bytes"));
        if len > (rest.len() - 9) as u64 {
            return fail(
                self,
                format!(
                    "opcode 0x{op:02x} claims {len} bytes, {} remain",
                    rest.len() - 9
                ),
            );
        }
        let body = &rest[9..9 + len as usize];
        if let Err(why) = check_body(op, body) {
            return fail(self, format!("opcode 0x{op:02x}: {why}"));
        }
        self.pos += 9 + len as usize;
        match mcap::parse_record(op, body) {
            Ok(r) => Some(Ok(r)),
            Err(e) => fail(self, format!("opcode 0x{op:02x}: {e}")),
        }
    }
}

/// A cursor over one record body that checks every claimed length against what remains.
struct Body<'b> {
    b: &'b [u8],
    p: usize,
}

impl Body<'_> {
    fn left(&self) -> usize {
        self.b.len() - self.p
    }

    fn skip(&mut self, n: usize, what: &str) -> Result<(), String> {
        if n > self.left() {
            return Err(format!("{what}: needs {n} bytes, {} remain", self.left()));
        }
        self.p += n;
        Ok(())
    }

    fn u32(&mut self, what: &str) -> Result<u32, String> {
        let at = self.p;
        self.skip(4, what)?;
        Ok(u32::from_le_bytes(
            self.b[at..at + 4].try_into().expect("4"),
        ))
    }

    fn u64(&mut self, what: &str) -> Result<u64, String> {
        let at = self.p;
        self.skip(8, what)?;
        Ok(u64::from_le_bytes(
            self.b[at..at + 8].try_into().expect("8"),
        ))
    }

    /// A u32-prefixed string (or byte run).
    fn string(&mut self, what: &str) -> Result<(), String> {
        let n = self.u32(what)? as usize;
        self.skip(n, what)
    }

    /// A map or array whose u32 prefix is its length in bytes, of fixed-size entries (`entry`
    /// bytes: the length must be whole entries, as the crate reads whole entries until it has
    /// passed the length) or of string pairs (`entry` 0: each key and value is a prefixed string
    /// that must stay inside the map).
    fn map(&mut self, what: &str, entry: usize) -> Result<(), String> {
        let n = self.u32(what)? as usize;
        if n > self.left() {
            return Err(format!("{what}: claims {n} bytes, {} remain", self.left()));
        }
        if entry > 0 && !n.is_multiple_of(entry) {
            return Err(format!(
                "{what}: {n} bytes are not whole {entry}-byte entries"
            ));
        }
        if entry == 0 {
            let mut inner = Body {
                b: &self.b[self.p..self.p + n],
                p: 0,
            };
            while inner.left() > 0 {
                inner.string(what)?;
                inner.string(what)?;
            }
        }
        self.p += n;
        Ok(())
    }
}

/// [`Body::map`]'s entry size for maps of string pairs.
const STRINGS: usize = 0;

/// Checks that every length in the body of a record with opcode `op` fits in the body (the
/// layouts of the MCAP specification; an unknown opcode has nothing to check).
pub fn check_body(op: u8, body: &[u8]) -> Result<(), String> {
    let mut b = Body { b: body, p: 0 };
    match op {
        op::HEADER => {
            b.string("profile")?;
            b.string("library")?;
        }
        op::FOOTER => b.skip(20, "footer")?,
        op::SCHEMA => {
            b.skip(2, "schema id")?;
            b.string("schema name")?;
            b.string("schema encoding")?;
            b.string("schema data")?;
        }
        op::CHANNEL => {
            b.skip(4, "channel ids")?;
            b.string("topic")?;
            b.string("message encoding")?;
            b.map("channel metadata", STRINGS)?;
        }
        op::MESSAGE => b.skip(22, "message header")?,
        op::CHUNK => {
            b.skip(28, "chunk header")?;
            b.string("chunk compression")?;
            let n = b.u64("chunk records length")?;
            if n > b.left() as u64 {
                return Err(format!(
                    "chunk records claim {n} bytes, {} remain",
                    b.left()
                ));
            }
        }
        op::MESSAGE_INDEX => {
            b.skip(2, "channel id")?;
            b.map("message index", 16)?;
        }
        op::CHUNK_INDEX => {
            b.skip(32, "chunk index")?;
            b.map("message index offsets", 10)?;
            b.skip(8, "message index length")?;
            b.string("chunk compression")?;
            b.skip(16, "chunk sizes")?;
        }
        op::ATTACHMENT => {
            b.skip(16, "attachment times")?;
            b.string("attachment name")?;
            b.string("media type")?;
            let n = b.u64("attachment length")?;
            if n.saturating_add(4) > b.left() as u64 {
                return Err(format!(
                    "attachment data claims {n} bytes and a CRC, {} remain",
                    b.left()
                ));
            }
        }
        op::ATTACHMENT_INDEX => {
            b.skip(40, "attachment index")?;
            b.string("attachment name")?;
            b.string("media type")?;
        }
        op::STATISTICS => {
            b.skip(8 + 2 + 16 + 16, "statistics")?;
            b.map("channel message counts", 10)?;
        }
        op::METADATA => {
            b.string("metadata name")?;
            b.map("metadata", STRINGS)?;
        }
        op::METADATA_INDEX => {
            b.skip(16, "metadata index")?;
            b.string("metadata name")?;
        }
        op::SUMMARY_OFFSET => b.skip(17, "summary offset")?,
        op::DATA_END => b.skip(4, "data end")?,
        _ => {}
    }
    Ok(())
}

/// The schema and channel records of the file's summary section, when its footer points at one
/// whose records all check out (else none: the summary is only a shortcut, the data section
/// defines every channel too).
pub fn summary_definitions(buf: &[u8]) -> Vec<Record<'_>> {
    // Footer record (1 + 8 + 20 bytes) then the closing magic.
    let footer_len = 9 + 20;
    let Some(footer_at) = buf.len().checked_sub(MAGIC.len() + footer_len) else {
        return Vec::new();
    };
    if !buf.ends_with(MAGIC) || buf[footer_at] != op::FOOTER {
        return Vec::new();
    }
    let start = u64::from_le_bytes(buf[footer_at + 9..footer_at + 17].try_into().expect("8"));
    let start = usize::try_from(start).unwrap_or(usize::MAX);
    if start < MAGIC.len() || start >= footer_at {
        return Vec::new();
    }
    let mut out = Vec::new();
    for r in Records::content(&buf[start..footer_at]) {
        match r {
            Ok(r @ (Record::Schema { .. } | Record::Channel(_))) => out.push(r),
            Ok(_) => {}
            Err(_) => return Vec::new(),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(op: u8, body: &[u8]) -> Vec<u8> {
        let mut v = vec![op];
        v.extend((body.len() as u64).to_le_bytes());
        v.extend(body);
        v
    }

    fn string(s: &[u8]) -> Vec<u8> {
        let mut v = (s.len() as u32).to_le_bytes().to_vec();
        v.extend(s);
        v
    }

    #[test]
    fn lengths_that_do_not_fit_their_record_stop_the_walk_before_parsing() {
        // A channel whose topic claims 2.3 GB: the mcap crate would reserve it.
        let mut channel = vec![1, 0, 1, 0];
        channel.extend(0x8900_0000u32.to_le_bytes());
        channel.extend(b"/topic");
        let mut file = MAGIC.to_vec();
        file.extend(record(
            op::HEADER,
            &[string(b"ros2"), string(b"x")].concat(),
        ));
        file.extend(record(op::CHANNEL, &channel));
        let items: Vec<_> = Records::file(&file).collect();
        assert!(matches!(items[0], Ok(Record::Header(_))));
        let e = items[1].as_ref().unwrap_err();
        assert!(e.contains("topic") && e.contains("remain"), "{e}");
        assert_eq!(items.len(), 2);
        // An attachment whose lengths leave no room for its CRC (the crate slices past them).
        let mut att = vec![0; 16];
        att.extend(string(b"a"));
        att.extend(string(b"b"));
        att.extend(8u64.to_le_bytes());
        att.extend([0; 8]);
        assert!(check_body(op::ATTACHMENT, &att)
            .unwrap_err()
            .contains("CRC"));
        // A string map entry running out of its map.
        let mut meta = string(b"m");
        let entries = [string(b"k"), (100u32).to_le_bytes().to_vec()].concat();
        meta.extend((entries.len() as u32).to_le_bytes());
        meta.extend(entries);
        assert!(check_body(op::METADATA, &meta).is_err());
        // A chunk index whose offsets map is not whole (u16, u64) entries: the crate would read
        // on into the compression string's length.
        let mut index = vec![0; 32];
        index.extend(5u32.to_le_bytes());
        index.extend([0; 5 + 8]);
        index.extend(string(b"zstd"));
        index.extend([0; 16]);
        assert!(check_body(op::CHUNK_INDEX, &index)
            .unwrap_err()
            .contains("whole"));
        // A record longer than the file, and no magic.
        let mut cut = MAGIC.to_vec();
        cut.extend(record(op::DATA_END, &[0; 4]));
        cut.truncate(cut.len() - 1);
        assert!(Records::file(&cut)
            .next()
            .unwrap()
            .unwrap_err()
            .contains("claims"));
        assert!(Records::file(b"not mcap").next().unwrap().is_err());
    }
}
