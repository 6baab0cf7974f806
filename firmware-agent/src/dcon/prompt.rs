//! DCoN and intuition prompts: text templates with `{placeholders}`, loaded from `prompts/` at run
//! time when a directory is given, with the shipped files compiled in as defaults.

use super::NavAction;
use std::path::Path;

pub const DEFAULT_DCON: &str = include_str!("../../../prompts/dcon.txt");
pub const DEFAULT_INTUITION: &str = include_str!("../../../prompts/intuition.txt");

#[derive(Debug, Clone, PartialEq)]
pub struct Templates {
    pub dcon: String,
    pub intuition: String,
}

#[derive(Debug, thiserror::Error)]
pub enum PromptError {
    #[error("cannot read prompt template {file}: {reason}")]
    Io {
        file: std::path::PathBuf,
        reason: std::io::Error,
    },
    #[error("prompt template {file} lacks the placeholder {placeholder}")]
    Missing {
        file: std::path::PathBuf,
        placeholder: &'static str,
    },
}

const DCON_PLACEHOLDERS: [&str; 4] = [
    "{instruction}",
    "{previous_plan}",
    "{observed}",
    "{actions}",
];

impl Default for Templates {
    fn default() -> Self {
        Self {
            dcon: DEFAULT_DCON.to_string(),
            intuition: DEFAULT_INTUITION.to_string(),
        }
    }
}

impl Templates {
    /// `dir/dcon.txt` and `dir/intuition.txt`; a missing file falls back to the compiled-in default,
    /// a file without the placeholders is an error naming it.
    pub fn load(dir: &Path) -> Result<Self, PromptError> {
        let mut t = Self::default();
        for (name, slot) in [
            ("dcon.txt", &mut t.dcon),
            ("intuition.txt", &mut t.intuition),
        ] {
            let file = dir.join(name);
            if file.exists() {
                *slot = std::fs::read_to_string(&file).map_err(|source| PromptError::Io {
                    file: file.clone(),
                    reason: source,
                })?;
            }
        }
        for p in DCON_PLACEHOLDERS {
            if !t.dcon.contains(p) {
                return Err(PromptError::Missing {
                    file: dir.join("dcon.txt"),
                    placeholder: p,
                });
            }
        }
        Ok(t)
    }
}

/// What the planner is asked at one decision.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DecisionRequest {
    pub instruction: String,
    /// The chain so far: `(action, landmark)` per earlier decision.
    pub previous: Vec<(NavAction, Option<String>)>,
    /// Labels of the object instances observed so far.
    pub observed: Vec<String>,
}

impl DecisionRequest {
    /// `Explore - Approach sofa - Exit doorway` (or `none yet`).
    pub fn chain(&self) -> String {
        if self.previous.is_empty() {
            return "none yet".into();
        }
        self.previous
            .iter()
            .map(|(a, l)| match l {
                Some(l) if !l.is_empty() => format!("{a} {l}"),
                _ => a.to_string(),
            })
            .collect::<Vec<_>>()
            .join(" - ")
    }

    pub fn render(&self, template: &str) -> String {
        let observed = if self.observed.is_empty() {
            "nothing yet".to_string()
        } else {
            self.observed.join(", ")
        };
        let actions = NavAction::ALL
            .iter()
            .map(|a| a.name())
            .collect::<Vec<_>>()
            .join(", ");
        template
            .replace("{instruction}", &self.instruction)
            .replace("{previous_plan}", &self.chain())
            .replace("{observed}", &observed)
            .replace("{actions}", &actions)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prompt_has_the_four_parts_and_the_episode_information() {
        let req = DecisionRequest {
            instruction: "Get me to a sofa quickly.".into(),
            previous: vec![
                (NavAction::Explore, None),
                (NavAction::Approach, Some("tv_monitor".into())),
            ],
            observed: vec!["tv_monitor".into(), "plant".into()],
        };
        let p = req.render(&Templates::default().dcon);
        for part in [
            "## Robot definition",
            "## Navigation strategy",
            "## Prediction format",
            "## Episode information",
        ] {
            assert!(p.contains(part), "{part}");
        }
        assert!(p.contains("Instruction: Get me to a sofa quickly."));
        assert!(p.contains("Previous plan: Explore - Approach tv_monitor"));
        assert!(p.contains("Observed objects: tv_monitor, plant"));
        assert!(p.contains("Move Forward, Turn Left"));
        assert!(
            !p.contains('{') || p.contains("{\"Reason\""),
            "no placeholder left: {p}"
        );
    }

    #[test]
    fn templates_load_from_a_directory_and_check_placeholders() {
        let dir = std::env::temp_dir().join(format!("instructnav-prompts-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("dcon.txt"), "Go: {instruction}").unwrap();
        let err = Templates::load(&dir).unwrap_err().to_string();
        assert!(
            err.contains("dcon.txt") && err.contains("{previous_plan}"),
            "{err}"
        );
        std::fs::write(
            dir.join("dcon.txt"),
            "{instruction} {previous_plan} {observed} {actions}",
        )
        .unwrap();
        let t = Templates::load(&dir).unwrap();
        assert!(t.dcon.starts_with("{instruction}"));
        assert_eq!(t.intuition, DEFAULT_INTUITION);
        std::fs::remove_dir_all(&dir).ok();
        // The shipped alternative set loads.
        let few_shot = Path::new(env!("CARGO_MANIFEST_DIR")).join("../prompts/few-shot");
        let t = Templates::load(&few_shot).unwrap();
        assert!(t.dcon.contains("Answer:"));
    }
}
