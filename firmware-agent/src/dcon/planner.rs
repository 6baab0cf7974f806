//! Planning backends behind one trait: given the rendered DCoN prompt (and the request it came from),
//! answer with text that [`super::parse::parse_dcon`] reads. LLM backends (local, remote, cassette)
//! implement it with a model; the two here need none:
//!
//! - [`HeuristicPlanner`]: the no-model baseline and the fallback, with general knowledge only: the
//!   object an instruction names ([`super::request`]) matched to observed labels by name, synonym or
//!   MiniLM similarity; a need matched to what home objects are for ([`super::affordances`]) by
//!   shared words or MiniLM similarity; step-by-step instructions followed as a route
//!   ([`super::route`]); Explore otherwise. It never sees a benchmark's phrasing or demand tables.
//! - [`OraclePlanner`]: simulator only, privileged — it is told the goal categories; an upper bound on
//!   planning, labelled as such in every output. [`super::expert::ExpertPlanner`] (also
//!   privileged) adds the instruction's route for step-by-step instructions: the teacher of
//!   `instructnav distil`.

use super::affordances::{self, Affordance};
use super::align::align;
use super::prompt::DecisionRequest;
use super::route::{next_answer, parse_route, RouteProgress, RouteStep};

#[derive(Debug, thiserror::Error)]
pub enum PlannerError {
    #[error("planner {name} failed: {message}")]
    Failed { name: String, message: String },
}

/// What a privileged planner is told about an episode before it starts (simulator only).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EpisodeGoal {
    pub episode: String,
    /// The goal categories (ObjNav: one; DDN: every satisfying category present; VLN: the stop
    /// landmark's).
    pub categories: Vec<String>,
    /// A step-by-step (VLN) instruction.
    pub step_by_step: bool,
}

pub trait Planner {
    fn name(&self) -> String;
    /// Reads privileged simulator state (an upper bound, not a result).
    fn privileged(&self) -> bool {
        false
    }
    /// The episode's true goal, given to privileged planners before [`Planner::reset`].
    fn set_goal(&mut self, _goal: &EpisodeGoal) {}
    /// The DCoN template this planner asks in, when it is not the agent's (a distilled model
    /// ships the one it was trained with); the caller renders the prompt with it.
    fn prompt_template(&self) -> Option<String> {
        None
    }
    /// A new episode with this instruction.
    fn reset(&mut self, instruction: &str);
    fn answer(&mut self, req: &DecisionRequest, prompt: &str) -> Result<String, PlannerError>;
    /// The time one answer may take, re-asks and retries included (the robot's decision
    /// deadline); planners that answer at once ignore it.
    fn set_deadline(&mut self, _deadline: std::time::Duration) {}
}

pub(crate) fn answer_json(reason: &str, action: &str, landmark: &str, flag: bool) -> String {
    serde_json::json!({"Reason": reason, "Action": action, "Landmark": landmark, "Flag": flag})
        .to_string()
}

/// Sentence-embedding similarity shared by the planner and the alignment step (MiniLM).
pub type SharedEmbedder =
    std::rc::Rc<std::cell::RefCell<dyn instructnav_models::embed::TextEmbedder>>;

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
pub(crate) fn target_or_explore(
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

/// MiniLM similarity of a need to a use phrase above which the use counts (cosine; tuned on the
/// train demands: direct needs score 0.5-0.8 with their uses, unrelated ones below 0.3).
pub const NEED_THRESHOLD: f32 = 0.42;
/// Uses within this much of the best-scoring object's also count (a thirst is served by several).
pub const NEED_MARGIN: f32 = 0.12;

/// What the instruction asks for, worked out once per episode.
#[derive(Debug, Clone, Default)]
struct Goal {
    /// Object phrases the instruction names, best first.
    objects: Vec<String>,
    /// Whether one of them is a known object (then needs are not consulted).
    names_object: bool,
    /// Home objects that serve the instruction's need, with their scores, best first.
    needs: Vec<(&'static Affordance, f32)>,
}

#[derive(Default)]
pub struct HeuristicPlanner {
    goal: Goal,
    exit_first: bool,
    decisions: usize,
    /// A step-by-step instruction's route ([`super::route`]), followed instead of `goal`.
    route: Option<Vec<RouteStep>>,
    progress: RouteProgress,
    /// MiniLM similarity for labels the keyword and synonym tables do not know.
    pub embedder: Option<SharedEmbedder>,
    /// Embeddings of the affordance uses, computed once.
    use_vectors: Option<Vec<Vec<f32>>>,
}

fn cosine(a: &[f32], b: &[f32]) -> f32 {
    let dot: f32 = a.iter().zip(b).map(|(x, y)| x * y).sum();
    let n = |v: &[f32]| v.iter().map(|x| x * x).sum::<f32>().sqrt().max(1e-9);
    dot / (n(a) * n(b))
}

impl HeuristicPlanner {
    pub fn with_embedder(embedder: Option<SharedEmbedder>) -> Self {
        Self {
            embedder,
            ..Self::default()
        }
    }

    /// The phrases an instruction names as goals, in priority order: a route's goal, else the
    /// object phrases ([`super::request::object_phrases`]). Landmark candidates for LLM schemas.
    pub fn targets_of(instruction: &str) -> (Vec<String>, bool) {
        let exit_first = first_clause_exits(instruction);
        if let Some(r) = parse_route(instruction) {
            if let Some(RouteStep::Stop(g)) = r.last() {
                return (vec![g.clone()], exit_first);
            }
        }
        (super::request::object_phrases(instruction), exit_first)
    }

    /// Whether `phrase` names a kind of object this planner knows, by name or synonym (not by
    /// embedding similarity: MiniLM puts "clothes" next to "wardrobe", and a need would be read
    /// as an object).
    fn is_object(phrase: &str) -> bool {
        let names: Vec<String> = affordances::HOME
            .iter()
            .flat_map(|e| e.names.iter().map(|n| n.to_string()))
            .collect();
        align(phrase, &names, None, 1.0).is_some()
    }

    /// Scores every home object's uses against the instruction: without an embedder by shared
    /// content words ([`affordances::keyword_score`]); with one, the best cosine over its use
    /// phrases plus 0.1 per shared content word (at most 3), so that one shared generic word ("by
    /// hand" and "wash my hands") does not outweigh the meaning. Keeps those at or above
    /// `max(NEED_THRESHOLD, best − NEED_MARGIN)`.
    fn needs_of(&mut self, instruction: &str) -> Vec<(&'static Affordance, f32)> {
        let words = affordances::content_stems(instruction);
        let mut scores: Vec<f32> = affordances::HOME
            .iter()
            .map(|e| affordances::keyword_score(&words, e))
            .collect();
        if let Some(e) = self.embedder.clone() {
            let mut e = e.borrow_mut();
            if self.use_vectors.is_none() {
                let uses: Vec<&str> = affordances::HOME
                    .iter()
                    .flat_map(|a| a.uses.iter().copied())
                    .collect();
                self.use_vectors = e.embed(&uses).ok();
            }
            if let (Some(uv), Ok(iv)) = (&self.use_vectors, e.embed(&[instruction])) {
                let mut k = 0;
                for (i, a) in affordances::HOME.iter().enumerate() {
                    let mut best = f32::MIN;
                    for _ in a.uses {
                        best = best.max(cosine(&iv[0], &uv[k]));
                        k += 1;
                    }
                    let hits = affordances::keyword_hits(&words, a).min(3);
                    scores[i] = best + 0.1 * hits as f32;
                }
            }
        }
        let best = scores.iter().copied().fold(0.0f32, f32::max);
        let floor = NEED_THRESHOLD.max(best - NEED_MARGIN);
        let mut out: Vec<(&'static Affordance, f32)> = affordances::HOME
            .iter()
            .zip(scores)
            .filter(|&(_, s)| s >= floor)
            .collect();
        out.sort_by(|a, b| b.1.total_cmp(&a.1));
        out
    }

    /// The observed label that serves a need best, if any.
    fn serving_label<'a>(&self, observed: &'a [String]) -> Option<(&'a str, f32)> {
        observed
            .iter()
            .filter_map(|l| {
                let e = affordances::entry_of(l)?;
                let s = self.goal.needs.iter().find(|(n, _)| std::ptr::eq(*n, e))?.1;
                Some((l.as_str(), s))
            })
            .max_by(|a, b| a.1.total_cmp(&b.1))
    }
}

/// "Exit the kitchen, ...": the first clause leaves the room.
fn first_clause_exits(instruction: &str) -> bool {
    matches!(
        parse_route(instruction).as_deref(),
        Some([RouteStep::Door(super::NavAction::Exit), ..])
    )
}

impl Planner for HeuristicPlanner {
    fn name(&self) -> String {
        "heuristic".into()
    }
    fn reset(&mut self, instruction: &str) {
        self.decisions = 0;
        self.route = parse_route(instruction);
        self.progress = RouteProgress::default();
        self.exit_first = first_clause_exits(instruction);
        let mut objects = super::request::object_phrases(instruction);
        let names_object = objects.iter().any(|o| Self::is_object(o));
        if names_object {
            // "The flowers need watering": the object is the flowers, not the water.
            objects.retain(|o| Self::is_object(o));
        }
        let needs = if names_object {
            Vec::new()
        } else {
            self.needs_of(instruction)
        };
        self.goal = Goal {
            objects,
            names_object,
            needs,
        };
    }
    fn answer(&mut self, req: &DecisionRequest, _prompt: &str) -> Result<String, PlannerError> {
        self.decisions += 1;
        let sim = self.embedder.as_ref().map(similarity_fn);
        let found = |name: &str| {
            if let Some(l) = align(name, &req.observed, None, 1.0) {
                return Some(l.to_string());
            }
            // A kind of object this planner knows matches labels of the same kind only ("the loo"
            // is the toilet), never a different known object that merely embeds close to it
            // (MiniLM puts "toilet" near "stool" and "dining chair" near "dining table").
            if let Some(kind) = affordances::entry_of(name) {
                return req
                    .observed
                    .iter()
                    .find(|l| affordances::entry_of(l).is_some_and(|k| std::ptr::eq(k, kind)))
                    .cloned();
            }
            let s = sim.as_ref().map(|f| f as &dyn Fn(&str, &str) -> f32);
            align(name, &req.observed, s, EMBED_THRESHOLD)
                .or_else(|| {
                    // Word by word, by name and synonym only: "the tv screen" is a tv.
                    name.split_whitespace()
                        .find_map(|w| align(w, &req.observed, None, 1.0))
                })
                .map(str::to_string)
        };
        if let Some(route) = &self.route {
            let (why, action, landmark, flag) = next_answer(route, &mut self.progress, found);
            return Ok(answer_json(&why, action.name(), &landmark, flag));
        }
        for o in &self.goal.objects {
            if let Some(label) = found(o) {
                let why = format!("{label} is observed and is the {o} asked for");
                return Ok(answer_json(&why, "Approach", &label, true));
            }
        }
        if !self.goal.names_object {
            if let Some((label, score)) = self.serving_label(&req.observed) {
                let why = format!("{label} serves the need (score {score:.2})");
                return Ok(answer_json(&why, "Approach", label, true));
            }
        }
        Ok(answer_json(
            "no goal object observed yet",
            "Explore",
            "",
            false,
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
    fn set_goal(&mut self, goal: &EpisodeGoal) {
        self.goals = goal.categories.clone();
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
    /// One answer's whole budget, re-asks included (default 30 s; the node sets its
    /// `decision_deadline_s`). A backend gets what is left of it for each request.
    pub deadline: std::time::Duration,
}

impl LlmPlanner {
    pub fn new(backend: Box<dyn instructnav_models::TextBackend>, label: &str) -> Self {
        Self {
            backend,
            reasks: 2,
            label: label.to_string(),
            deadline: instructnav_models::GenerateOptions::default().deadline,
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
    fn prompt_template(&self) -> Option<String> {
        self.backend.prompt_template()
    }
    fn set_deadline(&mut self, deadline: std::time::Duration) {
        self.deadline = deadline;
    }
    fn reset(&mut self, _instruction: &str) {}
    fn answer(&mut self, req: &DecisionRequest, prompt: &str) -> Result<String, PlannerError> {
        use instructnav_models::{ChatMessage, ChatRequest, GenerateOptions, Role};
        // A distilled model is asked in the prompt it was trained on.
        let own = self.backend.prompt_template().map(|t| req.render(&t));
        let prompt = own.as_deref().unwrap_or(prompt);
        let mut req = ChatRequest {
            messages: vec![ChatMessage::text(Role::User, prompt)],
            options: GenerateOptions {
                max_tokens: 200,
                json_schema: Some(Self::schema(req)),
                ..GenerateOptions::default()
            },
        };
        let mut last = String::new();
        let start = std::time::Instant::now();
        for _ in 0..=self.reasks {
            req.options.deadline = self.deadline.saturating_sub(start.elapsed());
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
            HeuristicPlanner::targets_of("Drive to a tv monitor.").0,
            ["tv monitor"]
        );
        assert_eq!(
            HeuristicPlanner::targets_of("Would you walk me over to the couch, please?").0,
            ["couch"]
        );
        let (t, exit) = HeuristicPlanner::targets_of(
            "Exit the bedroom, turn left, walk past the sofa and stop next to the fridge.",
        );
        assert_eq!(t, ["fridge"], "landmarks passed on the way are not goals");
        assert!(exit);
        assert!(!HeuristicPlanner::targets_of("Water would be nice right now.").1);
    }

    #[test]
    fn needs_are_served_by_what_objects_are_for() {
        let mut p = HeuristicPlanner::default();
        p.reset("My clothes are filthy and need washing.");
        let a = parse_dcon(&p.answer(&req(&["sofa", "washing_machine"]), "").unwrap()).unwrap();
        assert_eq!(a.landmark.as_deref(), Some("washing_machine"));
        p.reset("I would like to sit on a seat.");
        let a = parse_dcon(&p.answer(&req(&["fridge"]), "").unwrap()).unwrap();
        assert_eq!(a.action, NavAction::Explore, "a fridge is not a seat");
        // A named object is the only goal, even when something else serves the same need.
        p.reset("Please find a chair.");
        let a = parse_dcon(&p.answer(&req(&["sofa"]), "").unwrap()).unwrap();
        assert_eq!(a.action, NavAction::Explore);
        let a = parse_dcon(&p.answer(&req(&["sofa", "chair"]), "").unwrap()).unwrap();
        assert_eq!(a.landmark.as_deref(), Some("chair"));
        // The object of "the flowers need watering" is the flowers, and a known object is matched to its
        // own kind only ("the loo" is the toilet, never the stool beside it).
        p.reset("The flowers need watering today.");
        let a = parse_dcon(&p.answer(&req(&["bottle"]), "").unwrap()).unwrap();
        assert_eq!(a.action, NavAction::Explore);
        let a = parse_dcon(&p.answer(&req(&["bottle", "plant"]), "").unwrap()).unwrap();
        assert_eq!(a.landmark.as_deref(), Some("plant"));
        p.reset("Drive to the loo.");
        let a = parse_dcon(&p.answer(&req(&["stool"]), "").unwrap()).unwrap();
        assert_eq!(a.action, NavAction::Explore);
        let a = parse_dcon(&p.answer(&req(&["stool", "toilet"]), "").unwrap()).unwrap();
        assert_eq!(a.landmark.as_deref(), Some("toilet"));
    }

    #[test]
    fn heuristic_explores_until_the_goal_is_observed() {
        let mut p = HeuristicPlanner::default();
        p.reset("Get me to a sofa quickly.");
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
