//! Text from files and endpoints: TOML configs, suite and scenario JSON, planner answers,
//! chat-completion bodies, cassettes.

use super::{lossy, split_selector};
use instructnav_agent::config::{AgentConfig, EMBEDDED_AGENT_TOML, EMBEDDED_ROBOT_TOML};
use std::path::Path;

/// A TOML file of the kind `data[0]` picks: the agent file (with the shipped robot), a robot
/// file (with the shipped agent file), a simulator config, a backend config, a class table, or
/// a `labels.txt` class list.
pub fn config(data: &[u8]) {
    let Some((kind, rest)) = split_selector(data, 6) else {
        return;
    };
    let text = lossy(rest);
    let file = Path::new("fuzz.toml");
    let robot = Path::new("robot.toml");
    match kind {
        0 => drop(AgentConfig::from_strs(
            &text,
            file,
            EMBEDDED_ROBOT_TOML,
            robot,
        )),
        1 => drop(AgentConfig::from_strs(
            EMBEDDED_AGENT_TOML,
            Path::new("agent.toml"),
            &text,
            file,
        )),
        2 => drop(instructnav_sim::config::SimConfig::from_str(&text, file)),
        3 => drop(instructnav_models::BackendConfig::from_toml(&text, file)),
        4 => drop(instructnav_agent::io::ros::classes::ClassTable::parse_toml(
            &text, file,
        )),
        _ => drop(
            instructnav_agent::io::ros::classes::ClassTable::parse_lines(
                &text,
                Path::new("labels.txt"),
            ),
        ),
    }
}

/// A suite file (`data[0]` even) or an inspection scenario (odd).
pub fn json(data: &[u8]) {
    let Some((kind, rest)) = split_selector(data, 2) else {
        return;
    };
    let text = lossy(rest);
    let file = Path::new("fuzz.json");
    match kind {
        0 => drop(instructnav_sim::episodes::Suite::from_json(&text, file)),
        _ => drop(instructnav_agent::inspect::scenario::Scenario::from_json(
            &text, file,
        )),
    }
}

/// A planner's answer: as a DCoN answer, as an intuition judgement over `data[0] % 9` views, and
/// as an instruction the VLN route parser reads.
pub fn answers(data: &[u8]) {
    let Some((views, rest)) = split_selector(data, 9) else {
        return;
    };
    let text = lossy(rest);
    let _ = instructnav_agent::dcon::parse::parse_dcon(&text);
    let _ = instructnav_agent::dcon::parse::parse_direction(&text, views as usize);
    let _ = instructnav_agent::dcon::route::parse_route(&text);
}

/// The body of a `200` chat-completion response.
pub fn remote(data: &[u8]) {
    let _ = instructnav_models::remote::parse_completion(&lossy(data));
}

/// A cassette file.
pub fn cassette(data: &[u8]) {
    let _ = instructnav_models::cassette::Replay::from_reader(data, Path::new("fuzz.jsonl"));
}
