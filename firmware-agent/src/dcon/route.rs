//! Step-by-step (VLN) instructions as a route the heuristic planner follows, one step per
//! decision: the paper's Dynamic Chain-of-Navigation written out from the instruction's own
//! clauses instead of by an LLM.
//!
//! "Turn left, exit the bedroom, walk through the hallway, walk past the plant, turn right and
//! enter the office, walk past the bookshelf and stop next to the desk." becomes
//! `Exit doorway - Approach plant - Enter doorway - Approach bookshelf - Approach desk (Flag)`.
//! Why: answering "Approach desk" as soon as any desk is seen stopped the robot at a desk of the
//! room it started in (a third of the heuristic's VLN failures ended after one or two decisions);
//! following the rooms and landmarks in order leaves that room first, and the trajectory map then
//! keeps it from going back. Discrete vln-val: SR 0.66 → 0.82 (seed 7: 0.56 → 0.72).
//!
//! The turns are read and dropped: answered as Turn Left / Right / Around steps they cost SR
//! (0.76 with them; seed 7: 0.66): a turn's waypoint is a few metres into that sector, the next
//! re-plan comes 3 m later, and the doorway the instruction meant is no nearer for it.

use super::action::NavAction;
use super::align::normalise;

/// One step of a route.
#[derive(Debug, Clone, PartialEq)]
pub enum RouteStep {
    /// Exit / Enter: through the doorway into the next room.
    Door(NavAction),
    /// Walk past a landmark: approach it without stopping.
    Pass(String),
    /// The goal: approach it and stop.
    Stop(String),
}

/// Decisions spent looking for a landmark to walk past before the step is skipped.
pub const PASS_TRIES: usize = 2;

/// Words that end a route at an object ("stop next to the sofa", "wait by the bed").
const STOP_VERBS: &[&str] = &[
    "stop", "halt", "wait", "stay", "end", "finish", "park", "stand", "pause", "remain",
];

/// Phrases that leave the current room.
const EXIT_WORDS: &[&str] = &["exit", "leave", "out of", "get out", "outside the"];

/// Phrases that pass a landmark without stopping.
const PASS_WORDS: &[&str] = &["past", "pass", " by ", "alongside", "beside", "around the"];

/// Rooms of an ordinary home, by the names people use.
pub const ROOM_WORDS: &[&str] = &[
    "living room",
    "lounge",
    "sitting room",
    "family room",
    "front room",
    "kitchen",
    "bedroom",
    "bathroom",
    "washroom",
    "restroom",
    "dining room",
    "office",
    "study",
    "hallway",
    "hall",
    "corridor",
    "foyer",
    "entryway",
    "landing",
    "den",
    "laundry room",
    "utility room",
    "nursery",
    "guest room",
    "playroom",
    "pantry",
    "garage",
    "library",
    "master bedroom",
];

/// Words before a clause's verb that only join it to the last ("then", "after that").
const LEADS: &[&str] = &[
    "and then ",
    "then ",
    "after that ",
    "afterwards ",
    "next ",
    "finally ",
    "once there ",
    "and ",
    "now ",
    "lastly ",
];

fn has_word(clause: &str, w: &str) -> bool {
    clause
        .split(|c: char| !c.is_alphanumeric() && c != '-')
        .any(|x| x == w)
}

/// The object a clause names: the words after its last article ("pause beside the lamp" →
/// "lamp"), or a pronoun (`it`, `them`, `there`) for the caller to resolve.
fn object_of(clause: &str) -> Option<String> {
    let c = format!(" {clause}");
    let pos = [" the ", " a ", " an "]
        .iter()
        .filter_map(|m| c.rfind(m).map(|p| p + m.len()))
        .max();
    if let Some(p) = pos {
        let o = normalise(&c[p..]);
        // "the sofa on your left": the object, not where it is.
        let o = o
            .split(" on your ")
            .next()
            .unwrap_or("")
            .split(" to your ")
            .next()
            .unwrap_or("")
            .trim()
            .to_string();
        return (!o.is_empty()).then_some(o);
    }
    let last = clause.split_whitespace().last()?;
    ["it", "them", "there", "one"]
        .contains(&last)
        .then(|| "it".to_string())
}

/// The clauses of an instruction: split at sentence and clause punctuation and at "and" /
/// "then", without their leading connectors.
fn clauses(lower: &str) -> Vec<String> {
    lower
        .split([',', ';', '.', '!', '?', ':'])
        .flat_map(|c| c.split(" and "))
        .flat_map(|c| c.split(" then "))
        .map(|c| {
            let mut c = c.trim();
            while let Some(l) = LEADS.iter().find(|l| c.starts_with(*l)) {
                c = c[l.len()..].trim_start();
            }
            c.to_string()
        })
        .filter(|c| !c.is_empty())
        .collect()
}

/// The route of a step-by-step instruction, or `None` for one that names no object to stop at
/// (object goals, needs).
///
/// Each clause is read by what it does, in this order: a stop verb with an object (the goal;
/// "it" is the last object named before), leaving a room, a room named (walked through or
/// entered), a landmark passed; other clauses (turns) are dropped.
///
/// Rooms: the first room clause names the start room ("exit the bedroom": through its doorway;
/// "walk through the kitchen": already in it); after an exit, the next room clause names the room
/// the exit led into; every later room clause ("walk through the next bedroom", "enter the
/// office") is one more doorway.
pub fn parse_route(instruction: &str) -> Option<Vec<RouteStep>> {
    let lower = normalise(instruction);
    let mut steps = Vec::new();
    let mut in_a_room = false;
    let mut just_exited = false;
    let mut last_object: Option<String> = None;
    for c in clauses(&lower) {
        let is_stop = STOP_VERBS.iter().any(|v| has_word(&c, v)) || c.contains("come to a stop");
        let object = object_of(&c);
        if is_stop {
            let o = match object.as_deref() {
                Some("it") => last_object.clone(),
                Some(o) if ROOM_WORDS.contains(&o) => None,
                o => o.map(str::to_string),
            };
            if let Some(o) = o {
                steps.push(RouteStep::Stop(o));
            }
            continue;
        }
        let room = ROOM_WORDS.iter().any(|r| c.contains(r));
        if EXIT_WORDS.iter().any(|w| c.contains(w)) && (room || c.starts_with("exit")) {
            steps.push(RouteStep::Door(NavAction::Exit));
            (in_a_room, just_exited) = (true, true);
        } else if room {
            // The room an exit led into is not one more doorway; the start room is none.
            if in_a_room && !just_exited {
                steps.push(RouteStep::Door(NavAction::Enter));
            }
            (in_a_room, just_exited) = (true, false);
        } else if PASS_WORDS.iter().any(|w| format!(" {c} ").contains(w)) {
            if let Some(o) = object.clone().filter(|o| o != "it") {
                steps.push(RouteStep::Pass(o));
            }
        }
        if let Some(o) = object.filter(|o| o != "it" && !ROOM_WORDS.contains(&o.as_str())) {
            last_object = Some(o);
        }
    }
    while matches!(steps.last(), Some(RouteStep::Stop(_))) && steps.len() >= 2 {
        // Two stops in a row ("stop at the bed and wait there"): the first is the goal.
        if let Some(RouteStep::Stop(_)) = steps.get(steps.len() - 2) {
            steps.pop();
        } else {
            break;
        }
    }
    matches!(steps.last(), Some(RouteStep::Stop(_))).then_some(steps)
}

/// Where a route stands: the current step and the decisions spent looking for its landmark.
#[derive(Debug, Clone, Default)]
pub struct RouteProgress {
    pub step: usize,
    pub tries: usize,
}

/// The answer for the current step: `(reason, action, landmark, flag)`. `found(name)` is the
/// observed label a landmark name matches, if any. A step whose answer has been given is done
/// (whatever the next decision's trigger: holding a doorway step across the 3 m re-plans sent the
/// robot from one doorway to the next, VLN SR 0.76 → 0.70), except the goal (answered until the
/// episode ends) and a landmark not seen yet (Explore for [`PASS_TRIES`] decisions, then skipped).
pub fn next_answer(
    route: &[RouteStep],
    progress: &mut RouteProgress,
    found: impl Fn(&str) -> Option<String>,
) -> (String, NavAction, String, bool) {
    loop {
        let Some(step) = route.get(progress.step) else {
            return (
                "the route is done".into(),
                NavAction::Explore,
                String::new(),
                false,
            );
        };
        match step {
            RouteStep::Door(a) => {
                progress.step += 1;
                let why = format!("step {} of the route: the next room", progress.step);
                return (why, *a, super::action::DOORWAY.into(), false);
            }
            RouteStep::Pass(l) => {
                if let Some(label) = found(l) {
                    progress.step += 1;
                    progress.tries = 0;
                    let why = format!("walk past the {label}");
                    return (why, NavAction::Approach, label, false);
                }
                if progress.tries < PASS_TRIES {
                    progress.tries += 1;
                    let why = format!("looking for the {l} to walk past");
                    return (why, NavAction::Explore, String::new(), false);
                }
                progress.step += 1;
                progress.tries = 0;
            }
            RouteStep::Stop(g) => {
                return match found(g) {
                    Some(label) => (
                        format!("{label} is the end of the route"),
                        NavAction::Approach,
                        label,
                        true,
                    ),
                    None => (
                        format!("looking for the {g}"),
                        NavAction::Explore,
                        String::new(),
                        false,
                    ),
                };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use RouteStep::*;

    #[test]
    fn vln_instructions_become_routes() {
        let r = parse_route(
            "Turn left, exit the bedroom, walk through the hallway, walk past the plant, turn \
             right and enter the office, walk past the bookshelf and stop next to the desk.",
        )
        .unwrap();
        assert_eq!(
            r,
            [
                Door(NavAction::Exit),
                Pass("plant".into()),
                Door(NavAction::Enter),
                Pass("bookshelf".into()),
                Stop("desk".into()),
            ]
        );
        // Two rooms walked through after the exit: the second is one more doorway.
        let r = parse_route(
            "Exit the dining room, walk through the bedroom, walk past the wardrobe, turn left \
             and walk through the next bedroom, enter the bathroom and stop next to the toilet.",
        )
        .unwrap();
        let doors = r.iter().filter(|s| matches!(s, Door(_))).count();
        assert_eq!(doors, 3, "{r:?}");
        assert_eq!(r.last(), Some(&Stop("toilet".into())));
        assert_eq!(parse_route("Get me to a sofa quickly."), None);
        assert_eq!(parse_route("Water would be nice right now."), None);
    }

    #[test]
    fn ordinary_english_routes() {
        let r = parse_route(
            "Leave the bedroom. Then bear left to go into the kitchen, go by the fridge and wait \
             by the sink.",
        )
        .unwrap();
        assert_eq!(
            r,
            [
                Door(NavAction::Exit),
                Pass("fridge".into()),
                Stop("sink".into())
            ]
        );
        let r = parse_route(
            "Walk out of the office; cut across the hall, and then hook right as you go into \
             the living room. There, pause beside the sofa.",
        )
        .unwrap();
        assert_eq!(
            r,
            [
                Door(NavAction::Exit),
                Door(NavAction::Enter),
                Stop("sofa".into())
            ]
        );
        // The goal named by a pronoun is the last object named.
        let r = parse_route("Go looking for a plant, then wait right beside it.").unwrap();
        assert_eq!(r, [Stop("plant".into())]);
        assert_eq!(parse_route("Turn around and stop."), None);
    }

    #[test]
    fn the_goal_waits_for_the_route() {
        let route =
            parse_route("Exit the kitchen, walk past the sofa and stop next to the bed.").unwrap();
        let mut p = RouteProgress::default();
        let seen = |labels: &'static [&'static str]| {
            move |l: &str| labels.iter().find(|x| **x == l).map(|x| x.to_string())
        };
        // A bed in the kitchen is in sight, but the route starts by leaving.
        let a = next_answer(&route, &mut p, seen(&["bed"]));
        assert_eq!(
            (a.1, a.2.as_str(), a.3),
            (NavAction::Exit, "doorway", false)
        );
        // No sofa yet: look for it, then give up on it.
        for _ in 0..PASS_TRIES {
            assert_eq!(
                next_answer(&route, &mut p, seen(&["bed"])).1,
                NavAction::Explore
            );
        }
        let a = next_answer(&route, &mut p, seen(&["bed"]));
        assert_eq!((a.1, a.2.as_str(), a.3), (NavAction::Approach, "bed", true));
        // With the sofa seen, it comes first.
        let mut p = RouteProgress::default();
        next_answer(&route, &mut p, seen(&[]));
        let a = next_answer(&route, &mut p, seen(&["sofa", "bed"]));
        assert_eq!(
            (a.1, a.2.as_str(), a.3),
            (NavAction::Approach, "sofa", false)
        );
        let a = next_answer(&route, &mut p, seen(&["sofa"]));
        assert_eq!(a.1, NavAction::Explore, "the goal is not seen yet");
    }
}
