//! The DCoN action vocabulary.
//!
//! The LLM may answer any of the eight actions of the paper; `Enter` and `Exit` are rewritten to
//! `Approach` with landmark [`DOORWAY`] before they reach the value maps ([`NavAction::normalise`]).

use std::fmt;
use std::str::FromStr;

/// The landmark that `Enter` / `Exit` approach.
pub const DOORWAY: &str = "doorway";

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum NavAction {
    Explore,
    Approach,
    #[serde(rename = "Move Forward")]
    MoveForward,
    #[serde(rename = "Turn Left")]
    TurnLeft,
    #[serde(rename = "Turn Right")]
    TurnRight,
    #[serde(rename = "Turn Around")]
    TurnAround,
    Enter,
    Exit,
}

impl NavAction {
    pub const ALL: [NavAction; 8] = [
        NavAction::Explore,
        NavAction::Approach,
        NavAction::MoveForward,
        NavAction::TurnLeft,
        NavAction::TurnRight,
        NavAction::TurnAround,
        NavAction::Enter,
        NavAction::Exit,
    ];

    pub fn name(self) -> &'static str {
        match self {
            NavAction::Explore => "Explore",
            NavAction::Approach => "Approach",
            NavAction::MoveForward => "Move Forward",
            NavAction::TurnLeft => "Turn Left",
            NavAction::TurnRight => "Turn Right",
            NavAction::TurnAround => "Turn Around",
            NavAction::Enter => "Enter",
            NavAction::Exit => "Exit",
        }
    }

    /// `Enter` / `Exit` → `Approach` + `doorway`; every other action keeps its landmark.
    pub fn normalise(self, landmark: Option<&str>) -> (NavAction, Option<&str>) {
        match self {
            NavAction::Enter | NavAction::Exit => (NavAction::Approach, Some(DOORWAY)),
            a => (a, landmark),
        }
    }

    /// Centre of the quarter sector this action rewards, relative to the robot heading (radians,
    /// counter-clockwise), for the four directional actions.
    pub fn sector_offset(self) -> Option<f32> {
        use std::f32::consts::{FRAC_PI_2, PI};
        match self {
            NavAction::MoveForward => Some(0.0),
            NavAction::TurnLeft => Some(FRAC_PI_2),
            NavAction::TurnRight => Some(-FRAC_PI_2),
            NavAction::TurnAround => Some(PI),
            _ => None,
        }
    }
}

impl fmt::Display for NavAction {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown action `{0}` (expected one of: Explore, Approach, Move Forward, Turn Left, Turn Right, Turn Around, Enter, Exit)")]
pub struct UnknownAction(pub String);

impl FromStr for NavAction {
    type Err = UnknownAction;

    /// Case-insensitive; spaces, `_` and `-` are interchangeable or may be left out
    /// (`"move_forward"`, `"MoveForward"`, `"turn around"` all parse).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let key: String = s
            .chars()
            .filter(|c| !matches!(c, ' ' | '_' | '-'))
            .flat_map(char::to_lowercase)
            .collect();
        NavAction::ALL
            .into_iter()
            .find(|a| a.name().replace(' ', "").to_lowercase() == key)
            .ok_or_else(|| UnknownAction(s.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_spellings_and_normalises_doors() {
        assert_eq!("move_forward".parse(), Ok(NavAction::MoveForward));
        assert_eq!("Turn Around".parse(), Ok(NavAction::TurnAround));
        assert_eq!("TURNLEFT".parse(), Ok(NavAction::TurnLeft));
        assert!("fly".parse::<NavAction>().is_err());
        assert_eq!(
            NavAction::Exit.normalise(Some("bedroom")),
            (NavAction::Approach, Some("doorway"))
        );
        assert_eq!(
            NavAction::Approach.normalise(Some("sofa")),
            (NavAction::Approach, Some("sofa"))
        );
        for a in NavAction::ALL {
            assert_eq!(a.name().parse(), Ok(a));
        }
    }
}
