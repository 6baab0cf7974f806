//! The privileged expert whose decisions a local model is distilled from (`instructnav distil`):
//! simulator only, told the episode's true goal categories (labelled privileged in every output).
//!
//! - Object and demand goals: Approach a goal category as soon as one is observed, with Flag
//!   (the agent stops on reaching it, within the success radius); Explore until then.
//! - Step-by-step instructions: the instruction's route ([`super::route`]: rooms left and
//!   entered through doorways, landmarks walked past), whose last step is the true goal category
//!   rather than the phrase the instruction uses for it; an instruction that reads as no route is
//!   treated as an object goal.
//!
//! Every answer is a pure function of what the planner's prompt shows (instruction, previous
//! plan, observed objects) plus the goal categories, so a student that reads the instruction well
//! can learn it.

use super::align::align;
use super::planner::{answer_json, target_or_explore, EpisodeGoal, Planner, PlannerError};
use super::prompt::DecisionRequest;
use super::route::{next_answer, parse_route, RouteProgress, RouteStep};

#[derive(Debug, Default)]
pub struct ExpertPlanner {
    goal: EpisodeGoal,
    route: Option<Vec<RouteStep>>,
    progress: RouteProgress,
}

impl Planner for ExpertPlanner {
    fn name(&self) -> String {
        "expert".into()
    }
    fn privileged(&self) -> bool {
        true
    }
    fn set_goal(&mut self, goal: &EpisodeGoal) {
        self.goal = goal.clone();
    }
    fn reset(&mut self, instruction: &str) {
        self.progress = RouteProgress::default();
        self.route = None;
        if !self.goal.step_by_step {
            return;
        }
        let Some(goal) = self.goal.categories.first() else {
            return;
        };
        self.route = parse_route(instruction).map(|mut r| {
            match r.last_mut() {
                Some(RouteStep::Stop(g)) => *g = goal.clone(),
                _ => r.push(RouteStep::Stop(goal.clone())),
            }
            r
        });
    }
    fn answer(&mut self, req: &DecisionRequest, _prompt: &str) -> Result<String, PlannerError> {
        let Some(route) = &self.route else {
            return Ok(target_or_explore(&self.goal.categories, req, None));
        };
        // By name and synonym only: the goal is a category label, a landmark to pass is the
        // instruction's phrase.
        let found = |name: &str| align(name, &req.observed, None, 1.0).map(str::to_string);
        let (why, action, landmark, flag) = next_answer(route, &mut self.progress, found);
        Ok(answer_json(&why, action.name(), &landmark, flag))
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

    fn ask(p: &mut ExpertPlanner, observed: &[&str]) -> (NavAction, Option<String>, bool) {
        let a = parse_dcon(&p.answer(&req(observed), "").unwrap()).unwrap();
        (a.action, a.landmark, a.flag)
    }

    #[test]
    fn demand_goals_are_approached_once_observed() {
        let mut p = ExpertPlanner::default();
        p.set_goal(&EpisodeGoal {
            episode: "ddn-1".into(),
            categories: vec!["fridge".into(), "sink".into()],
            step_by_step: false,
        });
        p.reset("I could murder a cold drink.");
        assert_eq!(ask(&mut p, &["sofa"]).0, NavAction::Explore);
        assert_eq!(
            ask(&mut p, &["sofa", "sink"]),
            (NavAction::Approach, Some("sink".into()), true)
        );
    }

    #[test]
    fn a_route_ends_at_the_true_goal_category() {
        let mut p = ExpertPlanner::default();
        p.set_goal(&EpisodeGoal {
            episode: "vln-1".into(),
            categories: vec!["tv_monitor".into()],
            step_by_step: true,
        });
        p.reset("Exit the bedroom, walk past the plant and stop next to the television.");
        assert_eq!(
            ask(&mut p, &[]),
            (NavAction::Exit, Some("doorway".into()), false)
        );
        assert_eq!(
            ask(&mut p, &["plant"]),
            (NavAction::Approach, Some("plant".into()), false)
        );
        assert_eq!(ask(&mut p, &["plant"]).0, NavAction::Explore);
        assert_eq!(
            ask(&mut p, &["plant", "tv_monitor"]),
            (NavAction::Approach, Some("tv_monitor".into()), true)
        );
    }
}
