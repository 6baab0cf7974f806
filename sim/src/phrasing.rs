//! How people phrase instructions: families of phrasings per task, split into `train` (the
//! `*-mini` and `*-train` suites: tune on these) and `val` (the `*-val` suites: report these), and
//! the single `template` phrasing of the first suites (`*-template`, kept for continuity).
//!
//! Planner code never reads this module (the agent crate builds without the simulator; a test
//! checks that no val phrasing appears in its source).
//!
//! - ObjectNav: sentence templates with `{the}` (the object with "the") or `{a}` ("a" / "an"), and
//!   per category the names people use ([`object_names`]);
//! - VLN: per clause type (leave a room, walk through one, enter the last, pass a landmark, turn,
//!   stop) a vocabulary, and the connectors between clauses ([`VlnVocabulary`]);
//! - DDN: the demand bank in [`crate::demands`].

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Which phrasing family a suite draws from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    Train,
    Val,
    /// The one template of the first suites ("Find the sofa.").
    #[default]
    Template,
}

impl Split {
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Template => "template",
        }
    }
}

/// ObjectNav sentence templates.
pub const OBJNAV_TRAIN: &[&str] = &[
    "Find {the}.",
    "Go to {the}.",
    "Could you take me to {the}?",
    "Please navigate to {a}.",
    "I'm looking for {a}.",
    "Where is {the}? Take me there.",
    "Head over to {the}.",
    "Can you bring me to {the}, please?",
    "Look for {a} in the house.",
];

pub const OBJNAV_VAL: &[&str] = &[
    "I need to get to {the}.",
    "Show me where {the} is.",
    "Lead the way to {a}.",
    "Could you find {a} for me?",
    "Move to the nearest {o}.",
    "Help me locate {the}.",
    "I'd like to go over to {the}.",
    "Search the house for {a} and stop next to it.",
    "Take me over to {a}, would you?",
];

/// The names people use for an ObjectNav goal category, per split.
pub fn object_names(category: &str, split: Split) -> &'static [&'static str] {
    use Split::*;
    match (category, split) {
        ("chair", Train) => &["chair", "dining chair"],
        ("chair", Val) => &["chair", "seat with a backrest"],
        ("bed", Train) => &["bed", "double bed"],
        ("bed", Val) => &["bed", "place to sleep"],
        ("plant", Train) => &["plant", "potted plant"],
        ("plant", Val) => &["houseplant", "indoor plant", "plant"],
        ("toilet", Train) => &["toilet", "loo"],
        ("toilet", Val) => &["WC", "toilet", "lavatory"],
        ("tv_monitor", Train) => &["tv", "television"],
        ("tv_monitor", Val) => &["TV screen", "telly", "tv monitor"],
        ("sofa", Train) => &["sofa", "couch"],
        ("sofa", Val) => &["couch", "settee", "sofa"],
        _ => &[],
    }
}

/// "a" or "an" before `word` (by its first letter; "an" before a vowel, and before "WC"-like
/// initialisms read letter by letter).
fn article(word: &str) -> &'static str {
    let first = word.chars().next().unwrap_or('x');
    let initialism = word.len() <= 3 && word.chars().all(|c| c.is_ascii_uppercase());
    if "aeiou".contains(first.to_ascii_lowercase()) || (initialism && "FHLMNRSX".contains(first)) {
        "an"
    } else {
        "a"
    }
}

/// An ObjectNav instruction for `category` in `split` (`Template`: "Find the tv monitor.").
pub fn objnav_instruction(rng: &mut ChaCha8Rng, category: &str, split: Split) -> String {
    let readable = category.replace('_', " ");
    let (templates, names): (&[&str], &[&str]) = match split {
        Split::Template => return format!("Find the {readable}."),
        Split::Train => (OBJNAV_TRAIN, object_names(category, split)),
        Split::Val => (OBJNAV_VAL, object_names(category, split)),
    };
    let t = templates[rng.random_range(0..templates.len())];
    let o = if names.is_empty() {
        readable.as_str()
    } else {
        names[rng.random_range(0..names.len())]
    };
    t.replace("{the}", &format!("the {o}"))
        .replace("{a}", &format!("{} {o}", article(o)))
        .replace("{o}", o)
}

/// One clause of a step-by-step route (VLN), before it is put in words.
#[derive(Debug, Clone, PartialEq)]
pub enum Clause {
    /// A turn in place or at a door: `Left`, `Right`, `Around`.
    Turn(Turn),
    /// Leave the start room.
    Exit(String),
    /// Walk through a room on the way (`next`: the second of two rooms of one type in a row).
    Through { room: String, next: bool },
    /// Enter the goal's room.
    Enter { room: String, next: bool },
    /// Walk past a landmark.
    Pass(String),
    /// Stop next to the goal.
    Stop(String),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Turn {
    Left,
    Right,
    Around,
}

/// The words of one split for each clause type; `{r}` a room, `{o}` an object, `{d}` a side.
pub struct VlnVocabulary {
    pub exit: &'static [&'static str],
    pub through: &'static [&'static str],
    pub enter: &'static [&'static str],
    pub pass: &'static [&'static str],
    /// Left / right turns (`{d}` is "left" or "right").
    pub turn: &'static [&'static str],
    pub around: &'static [&'static str],
    pub stop: &'static [&'static str],
    /// Between a turn and the room clause it goes with.
    pub turn_joiners: &'static [&'static str],
    /// Between clauses, and before the last.
    pub connectors: &'static [&'static str],
    pub last_connectors: &'static [&'static str],
    /// "the next bedroom" for the second of two rooms of one type.
    pub next_room: &'static [&'static str],
}

pub const VLN_TRAIN: VlnVocabulary = VlnVocabulary {
    exit: &[
        "exit the {r}",
        "leave the {r}",
        "get out of the {r}",
        "go out of the {r}",
        "walk out of the {r}",
    ],
    through: &[
        "walk through the {r}",
        "go through the {r}",
        "cross the {r}",
        "pass through the {r}",
        "continue through the {r}",
    ],
    enter: &[
        "enter the {r}",
        "go into the {r}",
        "walk into the {r}",
        "head into the {r}",
        "step into the {r}",
    ],
    pass: &[
        "walk past the {o}",
        "go by the {o}",
        "pass the {o}",
        "walk by the {o}",
        "go past the {o}",
    ],
    turn: &[
        "turn {d}",
        "go {d}",
        "bear {d}",
        "take a {d}",
        "make a {d} turn",
    ],
    around: &["turn around", "turn back", "do a u-turn"],
    stop: &[
        "stop next to the {o}",
        "stop at the {o}",
        "wait by the {o}",
        "stop near the {o}",
        "end at the {o}",
    ],
    turn_joiners: &[" and ", ", then ", " to "],
    connectors: &[", ", ", then ", ". Then ", ", after that "],
    last_connectors: &[" and ", ", then ", ". Finally, "],
    next_room: &["next {r}", "second {r}"],
};

pub const VLN_VAL: VlnVocabulary = VlnVocabulary {
    exit: &[
        "step out of the {r}",
        "head out of the {r}",
        "make your way out of the {r}",
        "exit the {r}",
        "move out of the {r}",
    ],
    through: &[
        "make your way through the {r}",
        "head across the {r}",
        "move through the {r}",
        "traverse the {r}",
        "go across the {r}",
    ],
    enter: &[
        "proceed into the {r}",
        "continue into the {r}",
        "make your way into the {r}",
        "go inside the {r}",
        "come into the {r}",
    ],
    pass: &[
        "move past the {o}",
        "head past the {o}",
        "pass by the {o}",
        "continue past the {o}",
        "walk alongside the {o}",
    ],
    turn: &[
        "veer {d}",
        "swing {d}",
        "hang a {d}",
        "head {d}",
        "turn to the {d}",
    ],
    around: &["spin around", "turn yourself around", "reverse direction"],
    stop: &[
        "halt beside the {o}",
        "come to a stop by the {o}",
        "finish next to the {o}",
        "wait near the {o}",
        "stay by the {o}",
    ],
    turn_joiners: &[", and ", " before you ", " and then "],
    connectors: &[". After that, ", ", and then ", "; ", ". Next, "],
    last_connectors: &[", and ", ". Once there, ", "; then "],
    next_room: &["other {r}", "following {r}"],
};

/// Room names people use, per split.
pub fn room_names(room: &str, split: Split) -> &'static [&'static str] {
    use Split::*;
    match (room, split) {
        ("living room", Train) => &["living room", "lounge"],
        ("living room", Val) => &["living room", "sitting room"],
        ("office", Train) => &["office", "study"],
        ("office", Val) => &["office", "home office"],
        ("hallway", Train) => &["hallway", "hall"],
        ("hallway", Val) => &["hallway", "corridor"],
        ("bathroom", Val) => &["bathroom", "washroom"],
        ("kitchen", _) => &["kitchen"],
        ("bedroom", _) => &["bedroom"],
        ("dining room", _) => &["dining room"],
        ("bathroom", _) => &["bathroom"],
        _ => &[],
    }
}

fn pick<'a>(rng: &mut ChaCha8Rng, from: &[&'a str]) -> &'a str {
    from[rng.random_range(0..from.len())]
}

/// The route's clauses in words. `parts` groups clauses said together (a turn with the room clause
/// that follows it). `Template` reproduces the first suites' sentences exactly.
pub fn vln_instruction(
    rng: &mut ChaCha8Rng,
    parts: &[Vec<Clause>],
    split: Split,
) -> Option<String> {
    let text = match split {
        Split::Template => template_route(parts),
        Split::Train => worded_route(rng, parts, &VLN_TRAIN, split),
        Split::Val => worded_route(rng, parts, &VLN_VAL, split),
    };
    let mut chars = text.chars();
    let first = chars.next()?.to_uppercase().collect::<String>();
    Some(format!("{first}{}.", chars.as_str()))
}

fn template_route(parts: &[Vec<Clause>]) -> String {
    let turn = |t: Turn| match t {
        Turn::Left => "turn left",
        Turn::Right => "turn right",
        Turn::Around => "turn around",
    };
    let room = |r: &str, next: bool| {
        if next {
            format!("next {r}")
        } else {
            r.to_string()
        }
    };
    let words: Vec<String> = parts
        .iter()
        .map(|p| {
            p.iter()
                .map(|c| match c {
                    Clause::Turn(t) => turn(*t).to_string(),
                    Clause::Exit(r) => format!("exit the {r}"),
                    Clause::Through { room: r, next } => {
                        format!("walk through the {}", room(r, *next))
                    }
                    Clause::Enter { room: r, next } => format!("enter the {}", room(r, *next)),
                    Clause::Pass(o) => format!("walk past the {}", o.replace('_', " ")),
                    Clause::Stop(o) => format!("stop next to the {}", o.replace('_', " ")),
                })
                .collect::<Vec<_>>()
                .join(" and ")
        })
        .collect();
    let n = words.len();
    let mut text = String::new();
    for (i, p) in words.iter().enumerate() {
        if i > 0 {
            text.push_str(if i + 1 == n { " and " } else { ", " });
        }
        text.push_str(p);
    }
    text
}

fn worded_route(
    rng: &mut ChaCha8Rng,
    parts: &[Vec<Clause>],
    v: &VlnVocabulary,
    split: Split,
) -> String {
    let room = |rng: &mut ChaCha8Rng, r: &str, next: bool| {
        let names = room_names(r, split);
        let name = if names.is_empty() {
            r
        } else {
            pick(rng, names)
        };
        if next {
            pick(rng, v.next_room).replace("{r}", name)
        } else {
            name.to_string()
        }
    };
    let mut words = Vec::new();
    for p in parts {
        let mut said: Vec<String> = Vec::new();
        for c in p {
            let s = match c {
                Clause::Turn(Turn::Around) => pick(rng, v.around).to_string(),
                Clause::Turn(t) => {
                    let side = if *t == Turn::Left { "left" } else { "right" };
                    pick(rng, v.turn).replace("{d}", side)
                }
                Clause::Exit(r) => {
                    let name = room(rng, r, false);
                    pick(rng, v.exit).replace("{r}", &name)
                }
                Clause::Through { room: r, next } => {
                    let name = room(rng, r, *next);
                    pick(rng, v.through).replace("{r}", &name)
                }
                Clause::Enter { room: r, next } => {
                    let name = room(rng, r, *next);
                    pick(rng, v.enter).replace("{r}", &name)
                }
                Clause::Pass(o) => pick(rng, v.pass).replace("{o}", &o.replace('_', " ")),
                Clause::Stop(o) => pick(rng, v.stop).replace("{o}", &o.replace('_', " ")),
            };
            said.push(s);
        }
        let mut text = String::new();
        for (i, s) in said.iter().enumerate() {
            if i > 0 {
                text.push_str(pick(rng, v.turn_joiners));
            }
            text.push_str(s);
        }
        words.push(text);
    }
    let n = words.len();
    let mut text = String::new();
    for (i, p) in words.iter().enumerate() {
        if i > 0 {
            let c = if i + 1 == n {
                pick(rng, v.last_connectors)
            } else {
                pick(rng, v.connectors)
            };
            // Connectors that end a sentence bring their own capitalised word (". Then ").
            text.push_str(c);
        }
        text.push_str(p);
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn families_are_large_enough_and_disjoint() {
        assert!(OBJNAV_TRAIN.len() >= 8 && OBJNAV_VAL.len() >= 8);
        assert!(OBJNAV_TRAIN.iter().all(|t| !OBJNAV_VAL.contains(t)));
        for v in [&VLN_TRAIN, &VLN_VAL] {
            for (what, list) in [
                ("exit", v.exit),
                ("through", v.through),
                ("enter", v.enter),
                ("pass", v.pass),
                ("turn", v.turn),
                ("stop", v.stop),
            ] {
                assert!(list.len() >= 5, "{what}");
            }
        }
        // Eight or more per clause type across the two splits.
        let n = |a: &[&str], b: &[&str]| {
            let mut all: Vec<&str> = a.iter().chain(b).copied().collect();
            all.sort();
            all.dedup();
            all.len()
        };
        for (a, b) in [
            (VLN_TRAIN.exit, VLN_VAL.exit),
            (VLN_TRAIN.pass, VLN_VAL.pass),
            (VLN_TRAIN.turn, VLN_VAL.turn),
            (VLN_TRAIN.stop, VLN_VAL.stop),
            (VLN_TRAIN.connectors, VLN_VAL.connectors),
        ] {
            assert!(n(a, b) >= 8, "{a:?} {b:?}");
        }
    }

    #[test]
    fn instructions_read_as_sentences() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..50 {
            let s = objnav_instruction(&mut rng, "tv_monitor", Split::Val);
            assert!(
                !s.contains('{') && !s.contains(" a a") && !s.contains(" a i"),
                "{s}"
            );
        }
        assert_eq!(
            objnav_instruction(&mut rng, "tv_monitor", Split::Template),
            "Find the tv monitor."
        );
        assert_eq!(article("WC"), "a");
        assert_eq!(article("houseplant"), "a");
        assert_eq!(article("indoor plant"), "an");
        let parts = vec![
            vec![Clause::Exit("bedroom".into())],
            vec![
                Clause::Turn(Turn::Left),
                Clause::Enter {
                    room: "office".into(),
                    next: false,
                },
            ],
            vec![Clause::Pass("bookshelf".into())],
            vec![Clause::Stop("desk".into())],
        ];
        assert_eq!(
            vln_instruction(&mut rng, &parts, Split::Template).unwrap(),
            "Exit the bedroom, turn left and enter the office, walk past the bookshelf and stop next to the desk."
        );
        for _ in 0..30 {
            let s = vln_instruction(&mut rng, &parts, Split::Val).unwrap();
            assert!(
                s.ends_with('.') && !s.contains('{') && s.contains("desk"),
                "{s}"
            );
        }
    }
}
