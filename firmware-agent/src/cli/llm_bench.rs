//! `instructnav debug llm-bench --backend FILE.toml [--json]`: a local backend's speed on a DCoN
//! prompt, as one JSON line.

use anyhow::{Context, Result};
use instructnav_agent::dcon::planner::LlmPlanner;
use instructnav_agent::dcon::prompt::{DecisionRequest, Templates};
use instructnav_agent::dcon::NavAction;
use instructnav_models::config::{BackendConfig, Kind};
use instructnav_models::local::LocalBackend;
use instructnav_models::{ChatMessage, ChatRequest, GenerateOptions, Role, TextBackend};
use std::path::Path;

use super::peak_rss_mib;

/// A realistic decision: mid-episode, a few labels seen.
fn sample_request(step: usize) -> DecisionRequest {
    let mut observed: Vec<String> = ["chair", "door", "plant", "tv monitor", "sofa"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    observed.truncate(2 + step.min(3));
    DecisionRequest {
        instruction: "Exit the bedroom, turn left and stop at the fridge.".into(),
        previous: vec![(NavAction::Exit, Some("bedroom".into()))],
        observed,
    }
}

pub fn llm_bench(
    file: &Path,
    templates: &Templates,
    json: bool,
    gen_tokens: u32,
    prompt_out: Option<&Path>,
) -> Result<()> {
    let cfg = BackendConfig::load(file)?;
    if cfg.kind != Kind::Local {
        anyhow::bail!(
            "{}: llm-bench measures local backends (kind = \"local\")",
            file.display()
        );
    }
    let local = cfg
        .local
        .clone()
        .with_context(|| format!("{}: kind = \"local\" needs a [local] table", file.display()))?
        .relative_to(file);
    let mut b = LocalBackend::load(local, file)?;
    // A distilled adapter is asked in the template it was trained with, as the planner asks it.
    let dcon = b
        .prompt_template()
        .unwrap_or_else(|| templates.dcon.clone());
    let ask = |step: usize, schema: bool, max_tokens: u32| {
        let req = sample_request(step);
        ChatRequest {
            messages: vec![ChatMessage::text(Role::User, req.render(&dcon))],
            options: GenerateOptions {
                max_tokens,
                json_schema: schema.then(|| LlmPlanner::schema(&req)),
                ..GenerateOptions::default()
            },
        }
    };
    if let Some(out) = prompt_out {
        let req = ask(0, false, gen_tokens);
        let text = b.render(&req)?;
        let ids = b.tokenize(&text)?;
        let v = serde_json::json!({"prompt": text, "ids": ids, "gen_tokens": gen_tokens});
        std::fs::write(out, v.to_string())
            .with_context(|| format!("cannot write {}", out.display()))?;
    }
    // 1. Cold prompt (empty prefix cache) and unconstrained generation.
    let c = b.generate(&ask(0, false, gen_tokens))?;
    let cold = b.last;
    // 2. The same prompt constrained: the prefix cache covers all but its last token.
    let answer = b.generate(&ask(0, true, 200))?;
    let cons = b.last;
    // 3. The next decision: a different tail after the shared constant part.
    b.generate(&ask(1, true, 200))?;
    let next = b.last;
    let per = |s: f64, n: usize| if n == 0 { f64::NAN } else { s / n as f64 };
    let free_tok_s = per(cold.gen_s, cold.gen_tokens);
    let cons_tok_s = per(cons.gen_s, cons.gen_tokens);
    // The grammar's own cost per chosen token, relative to an unconstrained token.
    let chosen = cons.gen_tokens - cons.forced_tokens;
    let overhead = per(cons.grammar_s, chosen) / free_tok_s;
    let line = serde_json::json!({
        "backend": b.name(),
        "threads": b.threads(),
        "kernels": b.kernels(),
        "load_s": b.load_s,
        "prompt_tokens": cold.prompt_tokens,
        "prompt_tok_s": cold.prompt_tokens as f64 / cold.prompt_s,
        "gen_tokens": cold.gen_tokens,
        "gen_tok_s": 1.0 / free_tok_s,
        "constrained_tokens": cons.gen_tokens,
        "constrained_forced_tokens": cons.forced_tokens,
        "constrained_tok_s": 1.0 / cons_tok_s,
        "constrained_overhead": overhead,
        "constrained_answer_s": cons.gen_s,
        "next_decision_prompt_s": next.prompt_s,
        "next_decision_cached_tokens": next.cached_tokens,
        "next_decision_prompt_tokens": next.prompt_tokens,
        "next_decision_answer_s": next.gen_s,
        "next_decision_s": next.prompt_s + next.gen_s,
        "constrained_passes": cons.passes,
        "constrained_drafted_tokens": cons.drafted_tokens,
        "constrained_accepted_tokens": cons.accepted_tokens,
        "next_decision_passes": next.passes,
        "next_decision_drafted_tokens": next.drafted_tokens,
        "next_decision_accepted_tokens": next.accepted_tokens,
        "cold_prompt_s": cold.prompt_s,
        "peak_rss_mib": peak_rss_mib(),
    });
    if !json {
        eprintln!("unconstrained: {:?}", c.text);
        eprintln!("constrained:   {}", answer.text);
    }
    println!("{line}");
    Ok(())
}
