//! One decision from its answer to its plan, as pure steps that run wherever the planner runs:
//! [`interpret`] the DCoN answer (parse; a failure falls back to Explore and the fallback is
//! recorded; `Enter` / `Exit` become an approach to a doorway; the landmark aligned to an observed
//! label, exact → synonyms → embedding similarity ≥ [`EMBED_THRESHOLD`]; unobserved → Explore),
//! ask the intuition model given that step (paper Eq. 5), and [`plan_interpreted`] (value maps,
//! waypoint, A*; no path → Explore).
//!
//! A [`DecisionJob`] is everything a decision needs, taken when it falls due; an [`Answerer`]
//! (planner, intuition model, embedder) turns it into an [`Answered`]. The simulator and replay
//! answer in lock-step and plan on the agent; the robot node answers and plans on its decision
//! thread against a snapshot of the map, and the control thread adopts the plan.

use super::navigator::PendingDecision;
use crate::dcon::align::{align, Similarity};
use crate::dcon::parse::parse_dcon;
use crate::dcon::planner::{similarity_fn, Planner, PlannerError, SharedEmbedder, EMBED_THRESHOLD};
use crate::dcon::NavAction;
use crate::intuition::{DconStep, IntuitionJob, IntuitionModel, IntuitionOutcome};
use crate::{Decision, PlanOutcome};
use std::time::Instant;

/// A decision that fell due, with what answering it needs.
#[derive(Debug, Clone)]
pub struct DecisionJob {
    pub pending: PendingDecision,
    /// The w/o-DCoN ablation's first answer, reused instead of asking.
    pub reuse: Option<String>,
    /// The intuition query, when a multimodal model is configured.
    pub intuition: Option<IntuitionJob>,
    /// A direction given by the caller instead of a model's (the simulator's privileged oracle).
    pub fixed_yaw: Option<f32>,
}

/// The DCoN answer, read.
#[derive(Debug, Clone, PartialEq)]
pub struct Interpreted {
    /// The answer's text (empty when the planner failed).
    pub text: String,
    /// The planner answered (whether or not the answer parsed).
    pub planner_ok: bool,
    pub parse_error: Option<String>,
    /// The action to plan (after the fallbacks).
    pub action: NavAction,
    /// The landmark as answered.
    pub landmark: Option<String>,
    /// The normalised landmark aligned to an observed label.
    pub aligned: Option<String>,
    /// The answer's Flag.
    pub flag: bool,
    pub fallback: Option<String>,
}

/// Reads a DCoN answer against the labels `observed` when it was asked (`sim`: embedding
/// similarity for alignment).
pub fn interpret(
    answer: Result<String, PlannerError>,
    observed: &[String],
    sim: Option<Similarity>,
) -> Interpreted {
    let (text, mut fallback) = match answer {
        Ok(t) => (t, None),
        Err(e) => (String::new(), Some(format!("planner error: {e}"))),
    };
    let planner_ok = fallback.is_none();
    let parsed = parse_dcon(&text);
    let parse_error = parsed.as_ref().err().map(|e| e.to_string());
    let (mut action, landmark, flag) = match &parsed {
        Ok(a) => (a.action, a.landmark.clone(), a.flag),
        Err(e) => {
            fallback.get_or_insert(format!("unparsable answer ({e}): Explore"));
            (NavAction::Explore, None, false)
        }
    };
    let (norm_action, norm_landmark) = action.normalise(landmark.as_deref());
    let aligned = norm_landmark
        .and_then(|l| align(l, observed, sim, EMBED_THRESHOLD))
        .map(str::to_string);
    if norm_action == NavAction::Approach && aligned.is_none() {
        fallback.get_or_insert(format!(
            "landmark {:?} not observed: Explore",
            norm_landmark.unwrap_or("")
        ));
        action = NavAction::Explore;
    }
    Interpreted {
        text,
        planner_ok,
        parse_error,
        action,
        landmark,
        aligned,
        flag,
        fallback,
    }
}

/// Plans `i` through `apply` (the agent's own, or a planning core on a snapshot); a plan that
/// finds no path for anything but Explore falls back to Explore (recorded in `i`).
pub fn plan_interpreted(
    i: &mut Interpreted,
    intuition_yaw: Option<f32>,
    mut apply: impl FnMut(&Decision) -> PlanOutcome,
) -> PlanOutcome {
    let mut out = apply(&Decision {
        action: i.action,
        landmark: i.aligned.as_deref(),
        intuition_yaw,
    });
    if out.error.is_some() && i.action != NavAction::Explore {
        i.fallback
            .get_or_insert(format!("no path for {}: Explore", i.action));
        i.action = NavAction::Explore;
        out = apply(&Decision {
            action: NavAction::Explore,
            landmark: None,
            intuition_yaw,
        });
    }
    out
}

/// A job answered: the DCoN answer read, and the intuition model's pick for that step.
#[derive(Debug, Clone)]
pub struct Answered {
    pub interpreted: Interpreted,
    /// Wall-clock time of the DCoN answer (not deterministic; left out of replay outputs).
    pub latency_ms: f64,
    /// `(planner name, privileged)`.
    pub who: (String, bool),
    pub intuition: Option<IntuitionOutcome>,
    /// The yaw the intuition map uses: the caller's fixed one, else the model's.
    pub intuition_yaw: Option<f32>,
    /// The prompt the planner was asked in, when it has its own template (a distilled model's),
    /// which the decision record then shows instead of the navigator's.
    pub prompt: Option<String>,
}

/// Who answers decisions: the DCoN planner, the intuition model (optional) and the embedder used
/// for landmark alignment (optional). Lives where the answers are produced.
pub struct Answerer {
    pub planner: Box<dyn Planner>,
    pub intuition: Option<IntuitionModel>,
    pub embedder: Option<SharedEmbedder>,
    /// The instruction the planner was last reset for.
    instruction: Option<String>,
}

impl Answerer {
    pub fn new(planner: Box<dyn Planner>) -> Self {
        Answerer {
            planner,
            intuition: None,
            embedder: None,
            instruction: None,
        }
    }

    /// A new episode: the planner is reset for `instruction`.
    pub fn reset(&mut self, instruction: &str) {
        self.planner.reset(instruction);
        self.instruction = Some(instruction.to_string());
    }

    /// DCoN first, then (paper Eq. 5) the intuition model with the instruction and the DCoN step.
    /// An intuition failure leaves the intuition map empty for this decision (the outcome says
    /// why); it never fails the decision. A planner that was not reset for the job's instruction
    /// (the robot's instruction topic changed) is reset first.
    pub fn answer(&mut self, job: &DecisionJob) -> Answered {
        let instruction = &job.pending.request.instruction;
        if self.instruction.as_ref() != Some(instruction) {
            self.reset(&instruction.clone());
        }
        let t0 = Instant::now();
        let own = self
            .planner
            .prompt_template()
            .map(|t| job.pending.request.render(&t));
        let text = match &job.reuse {
            Some(a) => Ok(a.clone()),
            None => self.planner.answer(
                &job.pending.request,
                own.as_deref().unwrap_or(&job.pending.prompt),
            ),
        };
        let latency_ms = t0.elapsed().as_secs_f64() * 1e3;
        let sim = self.embedder.as_ref().map(similarity_fn);
        let sim = sim.as_ref().map(|f| f as &dyn Fn(&str, &str) -> f32);
        let interpreted = interpret(text, &job.pending.request.observed, sim);
        let intuition = match (&job.intuition, self.intuition.as_mut()) {
            (Some(q), Some(model)) => {
                let (action, landmark) =
                    interpreted.action.normalise(interpreted.aligned.as_deref());
                let action = action.to_string();
                let out = model.ask(
                    q,
                    DconStep {
                        action: &action,
                        landmark,
                    },
                );
                if let Some(e) = &out.error {
                    tracing::info!("intuition: {e} (answers {:?})", out.answers);
                }
                Some(out)
            }
            _ => None,
        };
        let intuition_yaw = job
            .fixed_yaw
            .or_else(|| intuition.as_ref().and_then(|o| o.yaw));
        Answered {
            prompt: own,
            interpreted,
            latency_ms,
            who: (self.planner.name(), self.planner.privileged()),
            intuition,
            intuition_yaw,
        }
    }
}
