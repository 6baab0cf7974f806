//! SentencePiece BPE over a GGUF vocabulary (`tokenizer.ggml.model = "llama"`: Gemma, Llama 2,
//! Mistral, Phi-3) in a few megabytes: the pieces in one string, an index sorted by text, a rank
//! per piece. The `tokenizers` BPE built from the same vocabulary
//! ([`super::tokenizer::GgufTokenizer::from_gguf_via_tokenizers`]) needs a table of every split
//! of every piece into two others (513 511 for Gemma 3's 262 144 pieces) and two hash maps of the
//! vocabulary, ~67 MB resident; this gives the same ids (a test on Gemma's vocabulary and the
//! `tokenizer` fuzz target compare the two on arbitrary text).
//!
//! Encoding `text`:
//! 1. control and user-defined pieces are matched whole in the raw text, leftmost-longest, and
//!    stand for themselves;
//! 2. each stretch between them gets `▁` in front when `add_space_prefix` and `▁` for each space;
//! 3. its characters are the first symbols — a character that is no piece becomes the `<0xXX>`
//!    pieces of its UTF-8 bytes (or the unknown piece, once per run, when the vocabulary lacks
//!    them);
//! 4. then, while some adjacent pair of symbols spells a normal piece of two or more characters,
//!    the pair that ranks first merges: higher score of the piece first, then its lower id, then
//!    the shorter left part, then the leftmost pair.
//!
//! Decoding drops control pieces, turns `▁` into spaces and runs of `<0xXX>` pieces into their
//! bytes (U+FFFD for each byte of a run that is not UTF-8).

use aho_corasick::{AhoCorasick, MatchKind};
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// SentencePiece token types as GGUF stores them.
const NORMAL: i32 = 1;
const CONTROL: i32 = 3;
const USER_DEFINED: i32 = 4;

pub struct SpmModel {
    /// Every piece's text, one after another; piece `i` is `text[start[i]..start[i + 1]]`.
    text: String,
    start: Vec<u32>,
    /// Piece ids sorted by text, the first id of a text only (the one a lookup gives).
    by_text: Vec<u32>,
    /// Per first id of a text: whether a control piece spells it.
    control: Vec<bool>,
    /// Per piece id: its place in the merge order when it is a normal piece of two or more
    /// characters that is the first id of its text (`u32::MAX`: never the result of a merge).
    rank: Vec<u32>,
    /// Whether the id is the first of its text (a later duplicate never comes out of a lookup
    /// and does not decode).
    first: Vec<bool>,
    /// Control and user-defined pieces, matched in the raw text; their ids.
    specials: Option<AhoCorasick>,
    special_ids: Vec<u32>,
    /// The ids of `<0x00>` ..= `<0xFF>` where the vocabulary has them.
    bytes: [Option<u32>; 256],
    unk: Option<u32>,
    space_prefix: bool,
}

impl SpmModel {
    /// From the vocabulary `tokens`, their `scores` and `types`, the unknown piece's id and
    /// whether `▁` is put in front of each stretch of text.
    pub fn new(
        tokens: &[String],
        scores: &[f32],
        types: &[i32],
        unk: u32,
        space_prefix: bool,
    ) -> Result<Self, String> {
        let n = tokens.len();
        if scores.len() != n || types.len() != n || u32::try_from(n).is_err() {
            return Err(format!(
                "{n} tokens but {} scores and {} types",
                scores.len(),
                types.len()
            ));
        }
        let mut text = String::with_capacity(tokens.iter().map(String::len).sum());
        let mut start = Vec::with_capacity(n + 1);
        for t in tokens {
            start.push(text.len() as u32);
            text.push_str(t);
        }
        start.push(text.len() as u32);
        let piece = |i: u32| &text[start[i as usize] as usize..start[i as usize + 1] as usize];
        let mut sorted: Vec<u32> = (0..n as u32).collect();
        sorted.sort_by(|&a, &b| piece(a).cmp(piece(b)).then(a.cmp(&b)));
        let mut first = vec![false; n];
        let mut by_text = Vec::with_capacity(n);
        for (k, &i) in sorted.iter().enumerate() {
            if k == 0 || piece(sorted[k - 1]) != piece(i) {
                first[i as usize] = true;
                by_text.push(i);
            }
        }
        // The merge order of the reference: normal pieces by score (highest first), then id;
        // a text that several normal pieces spell takes the place of the last of them.
        let mut order: Vec<u32> = (0..n as u32)
            .filter(|&i| types[i as usize] == NORMAL && piece(i).chars().nth(1).is_some())
            .collect();
        order.sort_by(|&a, &b| {
            scores[b as usize]
                .total_cmp(&scores[a as usize])
                .then(a.cmp(&b))
        });
        let mut rank = vec![u32::MAX; n];
        let lookup = |s: &str| -> Option<u32> {
            by_text
                .binary_search_by(|&i| piece(i).cmp(s))
                .ok()
                .map(|k| by_text[k])
        };
        for (place, &i) in order.iter().enumerate() {
            if let Some(id) = lookup(piece(i)) {
                rank[id as usize] = place as u32;
            }
        }
        let mut bytes = [None; 256];
        for (b, slot) in bytes.iter_mut().enumerate() {
            *slot = lookup(&format!("<0x{b:02X}>"));
        }
        // Control and user-defined pieces stand for the first id of their text, as the
        // reference's added tokens do; a text that a control piece spells never decodes.
        let (mut patterns, mut special_ids) = (Vec::new(), Vec::new());
        let (mut control, mut seen) = (vec![false; n], vec![false; n]);
        for (i, t) in tokens.iter().enumerate() {
            let ty = types[i];
            if (ty != CONTROL && ty != USER_DEFINED) || t.is_empty() {
                continue;
            }
            let Some(id) = lookup(t) else { continue };
            if ty == CONTROL {
                control[id as usize] = true;
            }
            if !std::mem::replace(&mut seen[id as usize], true) {
                patterns.push(t.as_str());
                special_ids.push(id);
            }
        }
        let specials = if patterns.is_empty() {
            None
        } else {
            Some(
                AhoCorasick::builder()
                    .match_kind(MatchKind::LeftmostLongest)
                    .build(&patterns)
                    .map_err(|e| format!("special pieces: {e}"))?,
            )
        };
        let unk = tokens.get(unk as usize).and_then(|u| lookup(u));
        Ok(SpmModel {
            text,
            start,
            by_text,
            rank,
            first,
            control,
            specials,
            special_ids,
            bytes,
            unk,
            space_prefix,
        })
    }

    fn piece(&self, i: u32) -> &str {
        &self.text[self.start[i as usize] as usize..self.start[i as usize + 1] as usize]
    }

    /// The first id whose piece is `s`.
    pub fn token_id(&self, s: &str) -> Option<u32> {
        self.by_text
            .binary_search_by(|&i| self.piece(i).cmp(s))
            .ok()
            .map(|k| self.by_text[k])
    }

    /// The piece of `id`, as the vocabulary spells it (`None` past the vocabulary or for a
    /// duplicate of an earlier piece).
    pub fn token_text(&self, id: u32) -> Option<&str> {
        (*self.first.get(id as usize)?).then(|| self.piece(id))
    }

    pub fn encode(&self, text: &str) -> Vec<u32> {
        let mut out = Vec::new();
        let mut at = 0;
        if let Some(ac) = &self.specials {
            for m in ac.find_iter(text) {
                self.encode_plain(&text[at..m.start()], &mut out);
                out.push(self.special_ids[m.pattern().as_usize()]);
                at = m.end();
            }
        }
        self.encode_plain(&text[at..], &mut out);
        out
    }

    /// One stretch of text without special pieces (steps 2–4 of the module docs).
    fn encode_plain(&self, raw: &str, out: &mut Vec<u32>) {
        if raw.is_empty() {
            return;
        }
        let mut s = String::with_capacity(raw.len() + 3);
        if self.space_prefix {
            s.push('▁');
        }
        for c in raw.chars() {
            s.push(if c == ' ' { '▁' } else { c });
        }
        // Symbols: a piece id; `None` marks a merged-away slot.
        let mut sym: Vec<Option<u32>> = Vec::with_capacity(s.len());
        let mut last_unknown = false;
        let mut buf = [0u8; 4];
        for c in s.chars() {
            let one = c.encode_utf8(&mut buf);
            if let Some(id) = self.token_id(one) {
                sym.push(Some(id));
                last_unknown = false;
                continue;
            }
            let bytes: Option<Vec<u32>> = one.bytes().map(|b| self.bytes[b as usize]).collect();
            match (bytes, self.unk) {
                (Some(ids), _) => {
                    sym.extend(ids.into_iter().map(Some));
                    last_unknown = false;
                }
                // One unknown piece for a run of characters outside the vocabulary.
                (None, Some(unk)) => {
                    if !last_unknown {
                        sym.push(Some(unk));
                    }
                    last_unknown = true;
                }
                (None, None) => {}
            }
        }
        let len = sym.len();
        let (mut prev, mut next): (Vec<usize>, Vec<usize>) = (
            (0..len).map(|i| i.wrapping_sub(1)).collect(),
            (1..=len).collect(),
        );
        // (rank, left part's length in bytes, position, merged id): the least first.
        let mut heap = BinaryHeap::new();
        // One buffer for every pair's text: no allocation per candidate.
        let mut joined = String::new();
        let mut candidate = |a: u32, b: u32| -> Option<(u32, usize, u32)> {
            let (pa, pb) = (self.piece(a), self.piece(b));
            joined.clear();
            joined.push_str(pa);
            joined.push_str(pb);
            let id = self.token_id(&joined)?;
            let r = self.rank[id as usize];
            (r != u32::MAX).then_some((r, pa.len(), id))
        };
        for i in 0..len.saturating_sub(1) {
            if let (Some(a), Some(b)) = (sym[i], sym[i + 1]) {
                if let Some((r, l, id)) = candidate(a, b) {
                    heap.push(Reverse((r, l, i, id)));
                }
            }
        }
        while let Some(Reverse((_, _, i, id))) = heap.pop() {
            let j = next[i];
            let (Some(a), Some(b)) = (sym[i], sym.get(j).copied().flatten()) else {
                continue;
            };
            // Stale: one side merged since this pair was seen.
            if candidate(a, b).map(|c| c.2) != Some(id) {
                continue;
            }
            sym[i] = Some(id);
            sym[j] = None;
            next[i] = next[j];
            if next[i] < len {
                prev[next[i]] = i;
            }
            if let Some(a) = prev.get(i).and_then(|&p| sym.get(p).copied().flatten()) {
                if let Some((r, l, m)) = candidate(a, id) {
                    heap.push(Reverse((r, l, prev[i], m)));
                }
            }
            if let Some(b) = sym.get(next[i]).copied().flatten() {
                if let Some((r, l, m)) = candidate(id, b) {
                    heap.push(Reverse((r, l, i, m)));
                }
            }
        }
        out.extend(sym.into_iter().flatten());
    }

    /// The text of `ids` (see the module docs); ids past the vocabulary are skipped.
    pub fn decode(&self, ids: &[u32]) -> String {
        let mut out = String::new();
        let mut run: Vec<u8> = Vec::new();
        let flush = |run: &mut Vec<u8>, out: &mut String| {
            if run.is_empty() {
                return;
            }
            match std::str::from_utf8(run) {
                Ok(s) => out.push_str(s),
                Err(_) => out.extend(std::iter::repeat_n('\u{FFFD}', run.len())),
            }
            run.clear();
        };
        for &id in ids {
            let Some(p) = self.token_text(id) else {
                continue;
            };
            if self.control[id as usize] {
                continue;
            }
            if let Some(b) = byte_piece(p) {
                run.push(b);
                continue;
            }
            flush(&mut run, &mut out);
            out.push_str(&p.replace('▁', " "));
        }
        flush(&mut run, &mut out);
        out
    }
}

/// `<0xAB>` → 0xAB.
pub(crate) fn byte_piece(t: &str) -> Option<u8> {
    let h = t.strip_prefix("<0x")?.strip_suffix('>')?;
    if h.len() != 2 {
        return None;
    }
    u8::from_str_radix(h, 16).ok()
}
