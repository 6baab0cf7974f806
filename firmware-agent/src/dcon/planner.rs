//! Planning backends behind one trait: given the rendered DCoN prompt (and the request it came from),
//! answer with text that [`super::parse::parse_dcon`] reads. LLM backends (local, remote, cassette)
//! implement it with a model; the two here need none:
//!
//! - [`HeuristicPlanner`]: instruction words and observed labels matched by keywords, synonyms and a
//!   small table of what satisfies common needs; Explore otherwise; step-by-step instructions
//!   followed as a route ([`super::route`]). A real baseline and the fallback.
//! - [`OraclePlanner`]: simulator only, privileged — it is told the goal categories; an upper bound on
//!   planning, labelled as such in every output.

use super::align::{align, normalise};
use super::prompt::DecisionRequest;
use super::route::{next_answer, parse_route, RouteProgress, RouteStep, STOP_MARKERS};

#[derive(Debug, thiserror::Error)]
pub enum PlannerError {
    #[error("planner {name} failed: {message}")]
    Failed { name: String, message: String },
}

pub trait Planner {
    fn name(&self) -> String;
    /// Reads privileged simulator state (an upper bound, not a result).
    fn privileged(&self) -> bool {
        false
    }
    /// A new episode with this instruction.
    fn reset(&mut self, instruction: &str);
    fn answer(&mut self, req: &DecisionRequest, prompt: &str) -> Result<String, PlannerError>;
}

/// Human needs and the objects that usually satisfy them, in a normal home.
const NEEDS: &[(&[&str], &[&str])] = &[
    (
        &["thirsty", "drink", "water"],
        &["bottle", "cup", "fridge", "kettle", "sink"],
    ),
    (
        &["hungry", "eat", "snack", "food"],
        &["fruit bowl", "fridge", "microwave", "oven"],
    ),
    (&["movie", "watch", "tv", "film"], &["tv monitor", "laptop"]),
    (&["wash my hands", "wash hands"], &["sink"]),
    (&["read"], &["book", "bookshelf"]),
    (
        &["tired", "lie down", "sleep", "nap", "rest"],
        &["bed", "sofa"],
    ),
    (&["toilet", "bathroom", "pee"], &["toilet"]),
    (&["work", "computer", "email"], &["laptop", "desk"]),
    (&["bath", "shower"], &["bathtub"]),
    (&["sit"], &["sofa", "chair", "armchair", "stool"]),
    (&["dry my hands", "towel"], &["towel"]),
    (&["laundry", "wash my clothes"], &["washing machine"]),
];

/// Objects the heuristic recognises when an instruction names them.
const OBJECTS: &[&str] = &[
    "chair",
    "bed",
    "plant",
    "toilet",
    "tv monitor",
    "sofa",
    "bottle",
    "cup",
    "fridge",
    "sink",
    "book",
    "laptop",
    "lamp",
    "oven",
    "dining table",
    "bathtub",
    "wardrobe",
    "nightstand",
    "desk",
    "bookshelf",
    "cabinet",
    "coffee table",
    "microwave",
    "kettle",
    "towel",
    "washing machine",
    "trash can",
    "counter",
    "stool",
    "fruit bowl",
    "pillow",
    "armchair",
];

fn answer_json(reason: &str, action: &str, landmark: &str, flag: bool) -> String {
    serde_json::json!({"Reason": reason, "Action": action, "Landmark": landmark, "Flag": flag})
        .to_string()
}

/// Sentence-embedding similarity shared by the planner and the alignment step (MiniLM).
pub type SharedEmbedder = std::rc::Rc<std::cell::RefCell<instructnav_models::embed::Embedder>>;

/// Cosine similarity above which an embedding match counts. Measured with all-MiniLM-L6-v2 on single
/// words: true synonyms 0.67-0.96 (stove~oven 0.676, dresser~wardrobe 0.706, cupboard~cabinet 0.735,
/// sofa~couch 0.856, refrigerator~fridge 0.964); related but different objects up to 0.61 (chair~sofa
/// 0.610, nightstand~bed 0.596, sink~toilet 0.520). Some synonyms stay below it (loveseat~sofa
/// 0.394), which is why the synonym table comes first.
pub const EMBED_THRESHOLD: f32 = 0.65;

/// The embedding similarity as the plain function alignment takes (errors count as no match).
pub fn similarity_fn(e: &SharedEmbedder) -> impl Fn(&str, &str) -> f32 + '_ {
    move |a, b| e.borrow_mut().similarity(a, b).unwrap_or(-1.0)
}

/// Approach the first target that is observed (final target: Flag), else Explore.
fn target_or_explore(
    targets: &[String],
    req: &DecisionRequest,
    embedder: Option<&SharedEmbedder>,
) -> String {
    let sim = embedder.map(similarity_fn);
    for t in targets {
        let s = sim.as_ref().map(|f| f as &dyn Fn(&str, &str) -> f32);
        if let Some(label) = align(t, &req.observed, s, EMBED_THRESHOLD) {
            return answer_json(
                &format!("{label} is observed and matches the goal"),
                "Approach",
                label,
                true,
            );
        }
    }
    answer_json("no goal object observed yet", "Explore", "", false)
}

#[derive(Default)]
pub struct HeuristicPlanner {
    targets: Vec<String>,
    exit_first: bool,
    decisions: usize,
    /// A step-by-step instruction's route ([`super::route`]), followed instead of `targets`.
    route: Option<Vec<RouteStep>>,
    progress: RouteProgress,
    /// MiniLM similarity for labels the keyword and synonym tables do not know.
    pub embedder: Option<SharedEmbedder>,
}

impl HeuristicPlanner {
    pub fn with_embedder(embedder: Option<SharedEmbedder>) -> Self {
        Self {
            embedder,
            ..Self::default()
        }
    }

    /// The objects an instruction points to, in priority order. An object named after "find",
    /// "go to" or "look for" is the only goal (the "tv" of "find the tv monitor" once added the
    /// movie-watching need's laptop, and the robot stopped at one); needs match whole words
    /// ("eat" is not in "seat").
    pub fn targets_of(instruction: &str) -> (Vec<String>, bool) {
        let lower = normalise(instruction).trim_end_matches('.').to_string();
        let mut targets: Vec<String> = Vec::new();
        let push = |targets: &mut Vec<String>, t: &str| {
            if !targets.iter().any(|x| x == t) {
                targets.push(t.to_string());
            }
        };
        // Step-by-step instructions end where to stop; that object is the goal, and the landmarks
        // passed on the way are not.
        let exit_first = lower.starts_with("exit")
            || lower
                .split(',')
                .next()
                .is_some_and(|c| c.contains("exit the"));
        for marker in STOP_MARKERS {
            if let Some(pos) = lower.rfind(marker) {
                push(
                    &mut targets,
                    normalise(&lower[pos + marker.len()..]).as_str(),
                );
                return (targets, exit_first);
            }
        }
        for marker in ["find ", "go to ", "look for "] {
            if let Some(pos) = lower.find(marker) {
                let rest = normalise(&lower[pos + marker.len()..]);
                let obj = rest
                    .split([',', '.'])
                    .next()
                    .unwrap_or("")
                    .trim()
                    .to_string();
                if !obj.is_empty() {
                    push(&mut targets, &obj);
                }
            }
        }
        if targets.iter().any(|t| OBJECTS.contains(&t.as_str())) {
            return (targets, exit_first);
        }
        let padded = format!(" {} ", lower.replace([',', '.', '!', '?'], " "));
        for (words, objects) in NEEDS {
            if words.iter().any(|w| padded.contains(&format!(" {w} "))) {
                for o in *objects {
                    push(&mut targets, o);
                }
            }
        }
        for o in OBJECTS {
            if lower.contains(o) {
                push(&mut targets, o);
            }
        }
        (targets, exit_first)
    }
}

impl Planner for HeuristicPlanner {
    fn name(&self) -> String {
        "heuristic".into()
    }
    fn reset(&mut self, instruction: &str) {
        (self.targets, self.exit_first) = Self::targets_of(instruction);
        self.decisions = 0;
        self.route = parse_route(instruction);
        self.progress = RouteProgress::default();
    }
    fn answer(&mut self, req: &DecisionRequest, _prompt: &str) -> Result<String, PlannerError> {
        self.decisions += 1;
        if let Some(route) = &self.route {
            let sim = self.embedder.as_ref().map(similarity_fn);
            let found = |name: &str| {
                let s = sim.as_ref().map(|f| f as &dyn Fn(&str, &str) -> f32);
                align(name, &req.observed, s, EMBED_THRESHOLD).map(str::to_string)
            };
            let (why, action, landmark, flag) = next_answer(route, &mut self.progress, found);
            return Ok(answer_json(&why, action.name(), &landmark, flag));
        }
        if self.exit_first && self.decisions == 1 {
            return Ok(answer_json(
                "the instruction starts by leaving the room",
                "Exit",
                "doorway",
                false,
            ));
        }
        Ok(target_or_explore(
            &self.targets,
            req,
            self.embedder.as_ref(),
        ))
    }
}

/// Knows the goal categories (simulator only).
#[derive(Debug, Default)]
pub struct OraclePlanner {
    pub goals: Vec<String>,
}

impl Planner for OraclePlanner {
    fn name(&self) -> String {
        "oracle".into()
    }
    fn privileged(&self) -> bool {
        true
    }
    fn reset(&mut self, _instruction: &str) {}
    fn answer(&mut self, req: &DecisionRequest, _prompt: &str) -> Result<String, PlannerError> {
        Ok(target_or_explore(&self.goals, req, None))
    }
}

/// A language model behind [`instructnav_models::TextBackend`]: the rendered prompt is sent as one
/// user message (greedy, seeded, the DCoN answer's JSON schema attached for servers that take it);
/// an answer that does not parse is re-asked up to `reasks` times with the parse error quoted.
pub struct LlmPlanner {
    pub backend: Box<dyn instructnav_models::TextBackend>,
    pub reasks: u32,
    pub label: String,
}

impl LlmPlanner {
    pub fn new(backend: Box<dyn instructnav_models::TextBackend>, label: &str) -> Self {
        Self {
            backend,
            reasks: 2,
            label: label.to_string(),
        }
    }

    /// The JSON schema of a DCoN answer to `req`: the action one of the DCoN actions, the landmark
    /// one of the observed labels, the labels the instruction names, `doorway`, or empty (for
    /// Explore). Local backends decode under it (the answer always parses); remote ones get it as
    /// `response_format`.
    pub fn schema(req: &DecisionRequest) -> serde_json::Value {
        let actions: Vec<&str> = super::NavAction::ALL.iter().map(|a| a.name()).collect();
        let mut landmarks: Vec<String> = req.observed.clone();
        landmarks.extend(HeuristicPlanner::targets_of(&req.instruction).0);
        landmarks.push("doorway".into());
        landmarks.push(String::new());
        let mut seen = std::collections::HashSet::new();
        landmarks.retain(|l| seen.insert(l.clone()));
        serde_json::json!({
            "type": "object",
            "properties": {
                "Reason": {"type": "string"},
                "Action": {"type": "string", "enum": actions},
                "Landmark": {"type": "string", "enum": landmarks},
                "Flag": {"type": "boolean"}
            },
            "required": ["Reason", "Action", "Landmark", "Flag"],
            "additionalProperties": false
        })
    }
}

impl Planner for LlmPlanner {
    fn name(&self) -> String {
        self.label.clone()
    }
    fn reset(&mut self, _instruction: &str) {}
    fn answer(&mut self, req: &DecisionRequest, prompt: &str) -> Result<String, PlannerError> {
        use instructnav_models::{ChatMessage, ChatRequest, GenerateOptions, Role};
        let mut req = ChatRequest {
            messages: vec![ChatMessage::text(Role::User, prompt)],
            options: GenerateOptions {
                max_tokens: 200,
                json_schema: Some(Self::schema(req)),
                ..GenerateOptions::default()
            },
        };
        let mut last = String::new();
        for _ in 0..=self.reasks {
            let c = self
                .backend
                .generate(&req)
                .map_err(|e| PlannerError::Failed {
                    name: self.backend.name(),
                    message: e.to_string(),
                })?;
            match super::parse::parse_dcon(&c.text) {
                Ok(_) => return Ok(c.text),
                Err(e) => {
                    req.messages
                        .push(ChatMessage::text(Role::Assistant, c.text.clone()));
                    req.messages.push(ChatMessage::text(
                        Role::User,
                        format!("Your answer could not be read ({e}). Answer with only the JSON object in the prediction format."),
                    ));
                    last = c.text;
                }
            }
        }
        // The caller parses again, records the failure and falls back to Explore.
        Ok(last)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dcon::parse::parse_dcon;
    use crate::dcon::NavAction;

    fn req(observed: &[&str]) -> DecisionRequest {
        DecisionRequest {
            instruction: String::new(),
            previous: vec![],
            observed: observed.iter().map(|s| s.to_string()).collect(),
        }
    }

    #[test]
    fn heuristic_targets_for_the_three_instruction_types() {
        assert_eq!(
            HeuristicPlanner::targets_of("Find the tv monitor.").0,
            ["tv monitor"],
            "a named object is the only goal"
        );
        let (t, _) = HeuristicPlanner::targets_of("I would like to sit on a seat.");
        assert!(!t.iter().any(|o| o == "fridge"), "{t:?}");
        assert_eq!(
            HeuristicPlanner::targets_of("I want to watch a movie.").0,
            ["tv monitor", "laptop"]
        );
        let (t, exit) = HeuristicPlanner::targets_of(
            "Exit the bedroom, turn left, walk past the sofa and stop next to the fridge.",
        );
        assert_eq!(t, ["fridge"], "landmarks passed on the way are not goals");
        assert!(exit);
        let (t, exit) = HeuristicPlanner::targets_of("I am thirsty.");
        assert_eq!(&t[..2], ["bottle", "cup"]);
        assert!(!exit);
    }

    #[test]
    fn heuristic_explores_until_the_goal_is_observed() {
        let mut p = HeuristicPlanner::default();
        p.reset("Find the sofa.");
        let a = parse_dcon(&p.answer(&req(&["plant"]), "").unwrap()).unwrap();
        assert_eq!(a.action, NavAction::Explore);
        let a = parse_dcon(&p.answer(&req(&["plant", "sofa"]), "").unwrap()).unwrap();
        assert_eq!(
            (a.action, a.landmark.as_deref(), a.flag),
            (NavAction::Approach, Some("sofa"), true)
        );
        let mut p = HeuristicPlanner::default();
        p.reset("Exit the kitchen and stop next to the bed.");
        let a = parse_dcon(&p.answer(&req(&[]), "").unwrap()).unwrap();
        assert_eq!(a.action, NavAction::Exit);
    }
}
