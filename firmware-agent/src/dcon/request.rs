//! What an instruction asks for, read with general English only: the object phrases it names.
//!
//! A phrase is a run of words that are not request words ("could you take me to"), function words
//! or generic place words ("the nearest", "in the house"), split at punctuation; runs that follow
//! an article ("the couch", "a tv screen") come first. "Would you walk me over to the couch?" →
//! `["couch"]`; "Point me to the TV screen." → `["tv screen"]`; "I have an essay to write." →
//! `["essay", "have", "write"]` (no object it knows: the planner then reads it as a need).

/// Words that are never part of an object's name in a request.
const FILLER: &[&str] = &[
    // function words and pronouns
    "a",
    "an",
    "the",
    "to",
    "of",
    "in",
    "on",
    "at",
    "for",
    "with",
    "and",
    "or",
    "but",
    "by",
    "from",
    "into",
    "onto",
    "over",
    "up",
    "down",
    "near",
    "nearest",
    "closest",
    "next",
    "some",
    "any",
    "one",
    "that",
    "this",
    "these",
    "those",
    "there",
    "here",
    "it",
    "its",
    "is",
    "are",
    "be",
    "was",
    "am",
    "i",
    "me",
    "my",
    "you",
    "your",
    "we",
    "us",
    "our",
    "he",
    "she",
    "they",
    "them",
    "where",
    "what",
    "which",
    "who",
    "how",
    "so",
    "then",
    "now",
    "again",
    "too",
    "just",
    "please",
    "kindly",
    "thanks",
    "thank",
    "hey",
    "ok",
    "okay",
    "would",
    "could",
    "can",
    "will",
    "shall",
    "should",
    "might",
    "may",
    "do",
    "does",
    "did",
    "i'm",
    "i'd",
    "i'll",
    "i've",
    "you'd",
    "let's",
    "let",
    "mind",
    "if",
    "as",
    "all",
    "way",
    "own",
    "around",
    "somewhere",
    "whole",
    "where's",
    "what's",
    "right",
    "quickly",
    "fast",
    "first",
    "not",
    "no",
    "yes",
    // request verbs
    "find",
    "go",
    "going",
    "take",
    "bring",
    "lead",
    "show",
    "help",
    "locate",
    "search",
    "look",
    "looking",
    "seek",
    "navigate",
    "head",
    "move",
    "get",
    "walk",
    "guide",
    "point",
    "see",
    "visit",
    "reach",
    "approach",
    "want",
    "need",
    "like",
    "love",
    "wish",
    "stop",
    "wait",
    "come",
    "stand",
    "make",
    "drive",
    "spot",
    "track",
    "hunt",
    "try",
    "give",
    "check",
    // generic places
    "house",
    "home",
    "place",
    "room",
    "area",
    "spot",
    "side",
    "front",
];

fn is_filler(w: &str) -> bool {
    FILLER.contains(&w)
}

/// The object phrases of `instruction`, best first (module docs).
pub fn object_phrases(instruction: &str) -> Vec<String> {
    let lower = instruction.to_lowercase();
    let mut after_article: Vec<String> = Vec::new();
    let mut others: Vec<String> = Vec::new();
    for chunk in lower.split([',', '.', '?', '!', ';', ':', '"']) {
        let words: Vec<&str> = chunk
            .split_whitespace()
            .map(|w| w.trim_matches(|c: char| !c.is_alphanumeric() && c != '\'' && c != '-'))
            .filter(|w| !w.is_empty())
            .collect();
        let mut run: Vec<&str> = Vec::new();
        let mut articled = false;
        let mut prev = "";
        let mut flush = |run: &mut Vec<&str>, articled: bool| {
            if run.is_empty() {
                return;
            }
            let p = run.join(" ").replace('_', " ");
            let list = if articled {
                &mut after_article
            } else {
                &mut others
            };
            if !list.contains(&p) {
                list.push(p);
            }
            run.clear();
        };
        for w in words {
            if is_filler(w) {
                flush(&mut run, articled);
            } else {
                if run.is_empty() {
                    articled = matches!(prev, "the" | "a" | "an" | "nearest" | "closest");
                }
                run.push(w);
            }
            prev = w;
        }
        flush(&mut run, articled);
    }
    after_article.retain(|p| !others.contains(p));
    after_article.extend(others);
    after_article
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_name_their_object() {
        assert_eq!(
            object_phrases("Would you walk me over to the couch?"),
            ["couch"]
        );
        assert_eq!(object_phrases("Point me to the TV screen."), ["tv screen"]);
        assert_eq!(object_phrases("Walk up to the closest chair."), ["chair"]);
        assert_eq!(object_phrases("Where's a potted plant?"), ["potted plant"]);
        assert_eq!(object_phrases("Drive to the tv_monitor"), ["tv monitor"]);
        assert_eq!(object_phrases("Where is the bed? Drive me there."), ["bed"]);
        assert!(object_phrases("Please go.").is_empty());
        assert_eq!(
            object_phrases("I have an essay to write."),
            ["essay", "have", "write"]
        );
    }
}
