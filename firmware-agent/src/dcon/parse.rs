//! Robust parsing of planner answers.
//!
//! DCoN answers: the first JSON object in the text (prose around it is ignored); if it is not valid
//! JSON, the authors' single-quoted Python-dict style (`{'Action': 'Explore', 'Flag': False}`) is
//! converted; failing that, `Key: value` pairs are read from the text. Keys are case-insensitive.
//! `Action` is required and must name one of the eight actions (a landmark written after it, as in
//! `"Approach sofa"`, is split off); `Landmark` empty / `none` / `null` means none; `Flag` defaults
//! to false. Intuition answers: `Judgement: Direction k` (k < the number of views) or `Stop`.

use super::NavAction;
use serde::Serialize;

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DconAnswer {
    pub reason: String,
    pub action: NavAction,
    pub landmark: Option<String>,
    pub flag: bool,
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error, Serialize)]
pub enum ParseError {
    #[error("empty answer")]
    Empty,
    #[error("no Action in the answer")]
    NoAction,
    #[error("unknown action `{0}`")]
    UnknownAction(String),
    #[error("no direction in the answer")]
    NoDirection,
    #[error("direction {0} is not one of the {1} views")]
    DirectionOutOfRange(u32, usize),
}

/// Balanced `{...}` substrings, outermost first, ignoring braces inside double or single quotes.
fn objects(text: &str) -> Vec<&str> {
    let b = text.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        if b[i] != b'{' {
            i += 1;
            continue;
        }
        let (mut depth, mut quote, mut j) = (0i32, 0u8, i);
        while j < b.len() {
            let c = b[j];
            if quote != 0 {
                if c == b'\\' {
                    j += 1;
                } else if c == quote {
                    quote = 0;
                }
            } else if c == b'"' {
                quote = c;
            } else if c == b'{' {
                depth += 1;
            } else if c == b'}' {
                depth -= 1;
                if depth == 0 {
                    out.push(&text[i..=j]);
                    break;
                }
            }
            j += 1;
        }
        i = j.max(i) + 1;
    }
    out
}

/// Python-dict style → JSON: single quotes that delimit keys / values become double quotes, and
/// `True` / `False` / `None` become JSON literals.
fn pythonish_to_json(s: &str) -> String {
    let chars: Vec<char> = s.chars().collect();
    let prev_sig = |k: usize| {
        chars[..k]
            .iter()
            .rev()
            .find(|c| !c.is_whitespace())
            .copied()
    };
    let next_sig = |k: usize| chars[k + 1..].iter().find(|c| !c.is_whitespace()).copied();
    let mut out = String::with_capacity(s.len());
    let mut in_str = false;
    for (k, &c) in chars.iter().enumerate() {
        if c == '\'' {
            let opens = !in_str && matches!(prev_sig(k), Some('{' | ':' | ','));
            let closes = in_str && matches!(next_sig(k), Some(':' | ',' | '}') | None);
            if opens || closes {
                in_str = !in_str;
                out.push('"');
                continue;
            }
        }
        if c == '"' && in_str {
            out.push_str("\\\"");
            continue;
        }
        out.push(c);
    }
    out.replace(": True", ": true")
        .replace(": False", ": false")
        .replace(": None", ": null")
}

fn field<'a>(
    obj: &'a serde_json::Map<String, serde_json::Value>,
    key: &str,
) -> Option<&'a serde_json::Value> {
    obj.iter()
        .find(|(k, _)| k.trim().eq_ignore_ascii_case(key))
        .map(|(_, v)| v)
}

fn as_text(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::String(s) => s.clone(),
        serde_json::Value::Null => String::new(),
        other => other.to_string(),
    }
}

/// `Key: value` pairs from free text (the last resort).
fn key_value(text: &str, key: &str) -> Option<String> {
    let lower = text.to_ascii_lowercase();
    let k = key.to_ascii_lowercase();
    let mut from = 0;
    while let Some(pos) = lower[from..].find(&k) {
        let start = from + pos + k.len();
        let rest = &text[start..];
        let rest = rest.trim_start_matches(['"', '\'', ' ', '*']);
        if let Some(v) = rest.strip_prefix(':') {
            let v = v.trim_start();
            let end = v.find(['\n', ',', '}']).unwrap_or(v.len());
            return Some(
                v[..end]
                    .trim()
                    .trim_matches(['"', '\'', '.', ' ', '*'])
                    .to_string(),
            );
        }
        from = start;
    }
    None
}

/// An action name at the start of `s`, and what follows it (a landmark written into the action).
fn action_prefix(s: &str) -> Result<(NavAction, Option<String>), ParseError> {
    let s = s.trim();
    if let Ok(a) = s.parse::<NavAction>() {
        return Ok((a, None));
    }
    let words: Vec<&str> = s.split_whitespace().collect();
    for n in (1..=2.min(words.len())).rev() {
        if let Ok(a) = words[..n].join(" ").parse::<NavAction>() {
            let rest = words[n..].join(" ");
            let rest = rest.trim_start_matches("the ").trim().to_string();
            return Ok((a, (!rest.is_empty()).then_some(rest)));
        }
    }
    Err(ParseError::UnknownAction(s.to_string()))
}

fn clean_landmark(s: &str) -> Option<String> {
    let t = s.trim().trim_matches(['"', '\'', '.']).trim();
    let none = ["", "none", "null", "n/a", "na", "nothing", "-"];
    (!none.contains(&t.to_ascii_lowercase().as_str())).then(|| t.to_string())
}

fn truthy(v: &str) -> bool {
    matches!(v.trim().to_ascii_lowercase().as_str(), "true" | "yes" | "1")
}

pub fn parse_dcon(text: &str) -> Result<DconAnswer, ParseError> {
    if text.trim().is_empty() {
        return Err(ParseError::Empty);
    }
    for obj in objects(text) {
        let value = serde_json::from_str::<serde_json::Value>(obj)
            .or_else(|_| serde_json::from_str(&pythonish_to_json(obj)));
        let Ok(serde_json::Value::Object(map)) = value else {
            continue;
        };
        let Some(action) = field(&map, "action") else {
            continue;
        };
        let (action, from_action) = action_prefix(&as_text(action))?;
        let landmark = field(&map, "landmark")
            .map(as_text)
            .and_then(|l| clean_landmark(&l))
            .or(from_action);
        let flag = match field(&map, "flag") {
            Some(serde_json::Value::Bool(b)) => *b,
            Some(v) => truthy(&as_text(v)),
            None => false,
        };
        let reason = field(&map, "reason").map(as_text).unwrap_or_default();
        return Ok(DconAnswer {
            reason,
            action,
            landmark,
            flag,
        });
    }
    let action = key_value(text, "action").ok_or(ParseError::NoAction)?;
    let (action, from_action) = action_prefix(&action)?;
    Ok(DconAnswer {
        reason: key_value(text, "reason").unwrap_or_default(),
        action,
        landmark: key_value(text, "landmark")
            .and_then(|l| clean_landmark(&l))
            .or(from_action),
        flag: key_value(text, "flag").is_some_and(|f| truthy(&f)),
    })
}

/// The multimodal model's choice.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Judgement {
    Direction(u32),
    Stop,
}

pub fn parse_direction(text: &str, n_views: usize) -> Result<Judgement, ParseError> {
    let t = text.trim();
    if t.is_empty() {
        return Err(ParseError::Empty);
    }
    let lower = t.to_ascii_lowercase();
    let body = lower.rsplit("judgement").next().unwrap_or(&lower);
    if let Some(pos) = body.find("direction") {
        let digits: String = body[pos + "direction".len()..]
            .trim_start_matches([' ', ':', '#', '*'])
            .chars()
            .take_while(|c| c.is_ascii_digit())
            .collect();
        let k: u32 = digits.parse().map_err(|_| ParseError::NoDirection)?;
        if k as usize >= n_views {
            return Err(ParseError::DirectionOutOfRange(k, n_views));
        }
        return Ok(Judgement::Direction(k));
    }
    if body.contains("stop") {
        return Ok(Judgement::Stop);
    }
    Err(ParseError::NoDirection)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ok(text: &str) -> DconAnswer {
        parse_dcon(text).unwrap_or_else(|e| panic!("{text}: {e}"))
    }

    #[test]
    fn corpus_of_real_looking_answers() {
        let a = ok(
            r#"{"Reason": "The sofa is usually in the living room.", "Action": "Explore", "Landmark": "", "Flag": false}"#,
        );
        assert_eq!(
            (a.action, a.landmark.clone(), a.flag),
            (NavAction::Explore, None, false)
        );
        assert!(a.reason.starts_with("The sofa"));

        let a = ok("Sure! Here is my plan:\n```json\n{\"Reason\": \"I see it\", \"Action\": \"Approach\", \"Landmark\": \"sofa\", \"Flag\": true}\n```\nGood luck!");
        assert_eq!(
            (a.action, a.landmark.as_deref(), a.flag),
            (NavAction::Approach, Some("sofa"), true)
        );

        // The authors' prompt format: single quotes and Python literals, an apostrophe in the text.
        let a = ok("{'Reason': \"It's likely behind the door\", 'Action': 'Exit', 'Landmark': 'bedroom', 'Flag': False}");
        assert_eq!(
            (a.action, a.landmark.as_deref(), a.flag),
            (NavAction::Exit, Some("bedroom"), false)
        );
        let a = ok("{'Reason': 'the robot's goal is near', 'Action': 'Move_Forward', 'Landmark': None, 'Flag': True}");
        assert_eq!(
            (a.action, a.landmark, a.flag),
            (NavAction::MoveForward, None, true)
        );

        // Missing keys: Flag and Landmark default.
        let a = ok(r#"{"action": "turn left"}"#);
        assert_eq!(
            (a.action, a.landmark, a.flag),
            (NavAction::TurnLeft, None, false)
        );

        // Landmark written into the action.
        let a = ok(r#"{"Action": "Approach the fridge"}"#);
        assert_eq!(
            (a.action, a.landmark.as_deref()),
            (NavAction::Approach, Some("fridge"))
        );

        // No JSON at all: key: value lines.
        let a = ok("Reason: nothing seen yet\nAction: Turn Around\nLandmark: none\nFlag: no");
        assert_eq!(
            (a.action, a.landmark, a.flag),
            (NavAction::TurnAround, None, false)
        );

        // An invented landmark parses; alignment decides what to do with it.
        let a = ok(r#"{"Action": "Approach", "Landmark": "golden statue"}"#);
        assert_eq!(a.landmark.as_deref(), Some("golden statue"));

        assert_eq!(
            parse_dcon(r#"{"Action": "Fly", "Landmark": "sofa"}"#),
            Err(ParseError::UnknownAction("Fly".into()))
        );
        assert_eq!(parse_dcon("I don't know."), Err(ParseError::NoAction));
        assert_eq!(parse_dcon("   "), Err(ParseError::Empty));
        assert_eq!(parse_dcon(r#"{"Reason": "x"}"#), Err(ParseError::NoAction));
    }

    #[test]
    fn directions() {
        assert_eq!(
            parse_direction("Judgement: Direction 3", 6),
            Ok(Judgement::Direction(3))
        );
        assert_eq!(
            parse_direction("The kitchen is on tile 2.\nJudgement: direction 2.", 6),
            Ok(Judgement::Direction(2))
        );
        assert_eq!(parse_direction("Judgement: Stop", 6), Ok(Judgement::Stop));
        assert_eq!(
            parse_direction("Judgement: Direction 13", 12),
            Err(ParseError::DirectionOutOfRange(13, 12))
        );
        assert_eq!(parse_direction("", 6), Err(ParseError::Empty));
        assert_eq!(parse_direction("no idea", 6), Err(ParseError::NoDirection));
    }

    /// The answer format of the authors' prompt (prompts/paper/): `Answer={...}` with single quotes
    /// and Python booleans; and a reasoning intuition answer whose judgement is on its last line.
    #[test]
    fn the_paper_prompts_answer_formats() {
        let a = ok("Answer={'Reason': 'a sofa is near the TV', 'Action': 'Approach', 'Landmark': 'sofa', 'Flag': True}");
        assert_eq!(
            (a.action, a.landmark.as_deref(), a.flag),
            (NavAction::Approach, Some("sofa"), true)
        );
        let text = "Thinking process: direction 2 shows a corridor, direction 4 a kitchen with the fridge.\nJudgement: Direction 4";
        assert_eq!(parse_direction(text, 6), Ok(Judgement::Direction(4)));
    }
}
