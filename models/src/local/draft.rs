//! Drafts for speculative constrained decoding, by lookup: the tokens that followed the answer's
//! last few tokens the last time they occurred in one of the model's recent answers. No second
//! model: a planner asked at every decision step gives answers that repeat themselves ("no goal
//! object observed yet", Explore). The prompt is not a source: drafts looked up there (as
//! prompt-lookup decoding does) were almost all rejected on DCoN answers (1 of 8 tokens kept on
//! `debug llm-bench`'s DCoN prompt), and each rejected token costs as much as a prompt token.
//!
//! A draft only proposes: the decoder runs it through the model in the same forward pass as the
//! tokens before it and keeps the longest prefix the grammar and the greedy choice would have
//! produced anyway ([`super::backend`]), so a wrong draft costs the longer pass, never the answer.

use std::collections::VecDeque;

/// The n-gram the lookup matches: the answer's last `MAX_KEY` tokens, down to `MIN_KEY`.
const MAX_KEY: usize = 4;
/// Shorter keys match almost anywhere and propose continuations that are mostly rejected.
const MIN_KEY: usize = 2;

/// The recent answers of one backend, most recent first, and the lookup over them.
#[derive(Debug, Clone)]
pub struct Drafter {
    answers: VecDeque<Vec<u32>>,
    keep: usize,
}

impl Drafter {
    /// Remembers the last `keep` answers.
    pub fn new(keep: usize) -> Self {
        Self {
            answers: VecDeque::with_capacity(keep),
            keep,
        }
    }

    /// Adds a finished answer's tokens (as decoded, closing literal included).
    pub fn remember(&mut self, answer: Vec<u32>) {
        if self.keep == 0 || answer.is_empty() {
            return;
        }
        if self.answers.len() == self.keep {
            self.answers.pop_back();
        }
        self.answers.push_front(answer);
    }

    /// At most `max` tokens that may follow `so_far` (the answer's tokens up to now): after the
    /// longest key (its last `MAX_KEY`..`MIN_KEY` tokens) found in the recent answers, most recent
    /// first, latest occurrence first. Empty when nothing matches.
    pub fn draft(&self, so_far: &[u32], max: usize) -> Vec<u32> {
        if max == 0 {
            return Vec::new();
        }
        for len in (MIN_KEY..=MAX_KEY.min(so_far.len())).rev() {
            let key = &so_far[so_far.len() - len..];
            for src in &self.answers {
                if let Some(end) = last_continued(src, key) {
                    return src[end..src.len().min(end + max)].to_vec();
                }
            }
        }
        Vec::new()
    }
}

/// Where the continuation of the latest occurrence of `key` in `src` starts, if some token
/// follows it.
fn last_continued(src: &[u32], key: &[u32]) -> Option<usize> {
    if src.len() <= key.len() {
        return None;
    }
    (0..src.len() - key.len())
        .rev()
        .find(|&i| &src[i..i + key.len()] == key)
        .map(|i| i + key.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_latest_answer_with_the_longest_key_proposes() {
        let mut d = Drafter::new(2);
        d.remember(vec![1, 2, 3, 4, 5, 6]);
        d.remember(vec![1, 2, 3, 9, 9, 6]);
        // The newer answer wins at equal key length.
        assert_eq!(d.draft(&[1, 2, 3], 8), [9, 9, 6]);
        // A longer key wins over a newer answer.
        assert_eq!(d.draft(&[7, 3, 4], 2), [5, 6]);
        // Capped at `max`, and nothing without a continuation or a key of two.
        assert_eq!(d.draft(&[1, 2], 1), [3]);
        assert!(d.draft(&[5, 6], 8).is_empty());
        assert!(d.draft(&[3], 8).is_empty());
        assert!(d.draft(&[1, 2], 0).is_empty());
    }

    #[test]
    fn old_answers_are_forgotten() {
        let mut d = Drafter::new(1);
        d.remember(vec![1, 2, 3]);
        d.remember(vec![4, 5, 6]);
        assert!(d.draft(&[1, 2], 8).is_empty());
        assert_eq!(d.draft(&[4, 5], 8), [6]);
        assert!(Drafter::new(0).draft(&[4, 5], 8).is_empty());
    }
}
