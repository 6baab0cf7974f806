//! What the objects of a home are for: general knowledge for the no-model planner, written for
//! homes in general (the kinds of objects household detectors and datasets name, COCO's among
//! them), not from any benchmark's tables.
//!
//! Each entry names an object (its usual names first) and the needs it serves, as short phrases of
//! what a person wants. A need is matched to an instruction by shared content words
//! ([`keyword_score`]) or, with a sentence-embedding model, by the similarity of the instruction
//! to each phrase (`dcon::planner`).

/// One kind of object and what it is for.
#[derive(Debug, Clone, Copy)]
pub struct Affordance {
    /// Names the object goes by, the most usual first.
    pub names: &'static [&'static str],
    /// What a person may want it for.
    pub uses: &'static [&'static str],
}

const fn a(names: &'static [&'static str], uses: &'static [&'static str]) -> Affordance {
    Affordance { names, uses }
}

/// Objects of an ordinary home and their uses.
pub static HOME: &[Affordance] = &[
    a(
        &["fridge", "refrigerator", "freezer"],
        &[
            "get a cold drink",
            "find something to eat",
            "eat something when hungry",
            "keep food cold",
            "keep drinks cool",
            "get milk or juice",
            "store groceries",
        ],
    ),
    a(
        &["sink", "basin", "washbasin"],
        &[
            "wash my hands",
            "get a glass of water from the tap",
            "rinse or wash dishes",
            "clean something dirty",
            "wash my face",
        ],
    ),
    a(
        &["kettle", "electric kettle"],
        &["boil water", "make tea", "make coffee", "have a hot drink"],
    ),
    a(
        &["cup", "mug", "glass"],
        &["have a drink", "drink some water", "have tea or coffee"],
    ),
    a(
        &["bottle", "water bottle"],
        &["have a drink", "drink some water", "quench thirst"],
    ),
    a(
        &["microwave", "microwave oven"],
        &[
            "heat up food",
            "warm leftovers",
            "reheat a meal",
            "make popcorn",
        ],
    ),
    a(
        &["oven", "stove", "cooker"],
        &[
            "cook a meal",
            "bake bread or a cake",
            "roast food",
            "heat food",
        ],
    ),
    a(&["toaster"], &["make toast", "have breakfast"]),
    a(&["dishwasher"], &["clean the dirty dishes"]),
    a(
        &[
            "fruit bowl",
            "fruit",
            "bowl of fruit",
            "apple",
            "banana",
            "orange",
        ],
        &[
            "eat something healthy",
            "have a piece of fruit",
            "have a snack",
        ],
    ),
    a(
        &["counter", "kitchen counter", "worktop", "countertop"],
        &[
            "prepare food",
            "chop vegetables",
            "put the shopping down",
            "a surface to work on in the kitchen",
        ],
    ),
    a(
        &["dining table", "table", "kitchen table"],
        &[
            "eat a meal at a table",
            "have dinner",
            "sit down to eat",
            "put plates on a table",
        ],
    ),
    a(
        &["coffee table"],
        &["put my drink down while on the couch", "put magazines down"],
    ),
    a(
        &["bed", "double bed"],
        &[
            "sleep",
            "go to bed",
            "take a nap",
            "lie down and rest",
            "I am tired",
        ],
    ),
    a(
        &["sofa", "couch", "settee"],
        &[
            "sit down and relax",
            "lie down for a while",
            "take a nap",
            "rest my legs",
            "watch tv comfortably",
        ],
    ),
    a(
        &["armchair", "easy chair"],
        &["sit down and relax", "take a seat", "rest my legs"],
    ),
    a(
        &["chair", "dining chair", "office chair"],
        &["sit down", "take a seat", "rest my feet"],
    ),
    a(&["stool", "bar stool"], &["sit down", "take a seat"]),
    a(&["bench"], &["sit down", "take a seat"]),
    a(
        &["pillow", "cushion"],
        &[
            "rest my head",
            "something soft to lean on",
            "support my neck",
        ],
    ),
    a(
        &["nightstand", "bedside table", "night table"],
        &[
            "put something down beside the bed",
            "keep my phone next to the bed",
            "a lamp by the bed",
        ],
    ),
    a(
        &["tv", "television", "tv monitor", "monitor", "screen"],
        &[
            "watch a movie",
            "watch television",
            "see the news",
            "watch a game or a show",
            "play video games",
        ],
    ),
    a(
        &["laptop", "computer", "notebook"],
        &[
            "work on a computer",
            "send an email",
            "browse the internet",
            "write a document",
            "join an online meeting",
            "watch a video",
        ],
    ),
    a(
        &["desk", "writing desk"],
        &[
            "work at a desk",
            "write something",
            "study",
            "do paperwork",
            "use a computer",
        ],
    ),
    a(
        &["book", "books", "novel", "dictionary", "magazine"],
        &["read a book", "read something", "learn something"],
    ),
    a(
        &["bookshelf", "bookcase", "shelf"],
        &["find a book to read", "read something", "put books away"],
    ),
    a(
        &["toilet", "wc", "loo", "lavatory"],
        &[
            "use the toilet",
            "go to the bathroom",
            "pee",
            "relieve myself",
        ],
    ),
    a(
        &["bathtub", "bath", "tub"],
        &[
            "take a bath",
            "have a warm soak",
            "wash myself",
            "relax in water",
        ],
    ),
    a(&["shower"], &["take a shower", "wash myself"]),
    a(
        &["towel"],
        &["dry my hands", "dry myself", "wipe something wet"],
    ),
    a(
        &["washing machine", "washer"],
        &["wash clothes", "do the laundry", "clean dirty clothes"],
    ),
    a(&["dryer", "tumble dryer"], &["dry clothes"]),
    a(
        &[
            "trash can",
            "bin",
            "garbage can",
            "wastebasket",
            "rubbish bin",
        ],
        &[
            "throw something away",
            "get rid of garbage",
            "dispose of waste",
        ],
    ),
    a(
        &["lamp", "light", "floor lamp"],
        &["turn on a light", "more light to see", "it is too dark"],
    ),
    a(
        &["plant", "potted plant", "houseplant", "flowers"],
        &[
            "water the plants",
            "look at something green",
            "decorate a room",
        ],
    ),
    a(
        &["wardrobe", "closet"],
        &[
            "get dressed",
            "find clothes to wear",
            "hang up clothes",
            "put a coat away",
        ],
    ),
    a(
        &["cabinet", "cupboard", "chest of drawers"],
        &[
            "put things away",
            "store dishes",
            "find supplies",
            "keep things tidy",
        ],
    ),
    a(&["mirror"], &["check how I look", "fix my hair"]),
    a(&["clock"], &["know the time"]),
    a(&["piano"], &["play music"]),
    a(&["vase"], &["put flowers in water"]),
];

/// Words that carry no need on their own (function words, pronouns, generic verbs).
const STOP: &[&str] = &[
    "a",
    "an",
    "the",
    "i",
    "me",
    "my",
    "mine",
    "you",
    "your",
    "we",
    "our",
    "it",
    "its",
    "is",
    "am",
    "are",
    "was",
    "be",
    "to",
    "of",
    "in",
    "on",
    "at",
    "for",
    "with",
    "and",
    "or",
    "some",
    "something",
    "somewhere",
    "want",
    "need",
    "would",
    "like",
    "could",
    "can",
    "please",
    "get",
    "have",
    "has",
    "do",
    "go",
    "just",
    "this",
    "that",
    "these",
    "those",
    "where",
    "what",
    "here",
    "there",
    "so",
    "too",
    "really",
    "very",
    "from",
    "up",
    "down",
    "out",
    "off",
    "while",
    "by",
    "about",
    "all",
    "any",
    "let",
    "let's",
    "make",
    "take",
    "put",
    "find",
    "where's",
    "i'm",
    "i'd",
    "i've",
    "it's",
    "time",
    "now",
    "bit",
    "little",
    "more",
];

/// A crude stem: lowercase, without common English suffixes, so "washing" meets "wash".
pub fn stem(word: &str) -> String {
    let w: String = word
        .trim_matches(|c: char| !c.is_alphanumeric() && c != '\'')
        .to_lowercase();
    for suf in ["ing", "ed", "es", "s", "y"] {
        if let Some(s) = w.strip_suffix(suf) {
            if s.len() >= 3 {
                return s.to_string();
            }
        }
    }
    w
}

/// The content-word stems of `text`.
pub fn content_stems(text: &str) -> Vec<String> {
    text.split(|c: char| c.is_whitespace() || c == ',' || c == '.' || c == '?' || c == '!')
        .map(|w| w.trim_matches(|c: char| !c.is_alphanumeric() && c != '\''))
        .filter(|w| !w.is_empty() && !STOP.contains(&w.to_lowercase().as_str()))
        .map(stem)
        .collect()
}

/// Content words an entry's uses share with the instruction's stems (each counted once).
pub fn keyword_hits(instruction: &[String], entry: &Affordance) -> usize {
    let mut seen: Vec<String> = Vec::new();
    for u in entry.uses {
        for s in content_stems(u) {
            if instruction.contains(&s) && !seen.contains(&s) {
                seen.push(s);
            }
        }
    }
    seen.len()
}

/// The score of shared words alone (no embedding model): 0 for none, else
/// `0.6 + 0.05 · (hits − 1)`, at most 0.8.
pub fn keyword_score(instruction: &[String], entry: &Affordance) -> f32 {
    match keyword_hits(instruction, entry) {
        0 => 0.0,
        h => (0.6 + 0.05 * (h - 1) as f32).min(0.8),
    }
}

/// The entry an object label belongs to: a label equal to one of its names (plurals, `_` and case
/// folded).
pub fn entry_of(label: &str) -> Option<&'static Affordance> {
    let l = super::align::normalise(label);
    let sing = |s: &str| {
        s.strip_suffix('s')
            .filter(|t| t.len() > 2)
            .unwrap_or(s)
            .to_string()
    };
    HOME.iter()
        .find(|e| e.names.iter().any(|n| *n == l || sing(n) == sing(&l)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stems_and_keywords_meet() {
        assert_eq!(stem("Washing"), "wash");
        assert_eq!(stem("clothes"), "cloth");
        let words = content_stems("My clothes need washing.");
        assert!(words.contains(&"cloth".to_string()) && words.contains(&"wash".to_string()));
        let washer = entry_of("washing_machine").unwrap();
        assert!(keyword_score(&words, washer) >= 0.6);
        assert_eq!(keyword_score(&content_stems("I am sleepy"), washer), 0.0);
        assert!(entry_of("tv_monitor").is_some() && entry_of("Beds").is_some());
        assert!(entry_of("spaceship").is_none());
    }
}
