//! `instructnav distil`: teach a small local model the decisions of the privileged expert
//! ([`instructnav_agent::dcon::expert`]).
//!
//! - `collect` runs train suites in the simulator and records, at every decision, the prompt the
//!   student will be asked (the student template, `prompts/student/dcon.txt` by default) and the
//!   expert's answer. Round 0 lets the expert drive; with `--student BACKEND` (DAgger), the student
//!   drives each decision with probability `1 − beta` while the expert's answer is still what is
//!   recorded, so the data covers the states the student's own mistakes lead to.
//! - `train` tokenizes those records exactly as the serving backend will (its chat template, the
//!   constrained decoder's segments) and trains a LoRA adapter on the CPU
//!   ([`instructnav_models::local::trainer`]).

use anyhow::{Context, Result};
use clap::Subcommand;
use indicatif::{ProgressBar, ProgressStyle};
use instructnav_agent::config::AgentConfig;
use instructnav_agent::dcon::expert::ExpertPlanner;
use instructnav_agent::dcon::planner::{EpisodeGoal, Planner, PlannerError};
use instructnav_agent::dcon::prompt::DecisionRequest;
use instructnav_agent::io::sim::policy::{Ablation, AgentPolicy, IntuitionSource, MapPictures};
use instructnav_sim::phrasing::Split;
use instructnav_sim::runner::{run_suite, HouseCache};
use std::cell::RefCell;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::rc::Rc;

/// The student prompt shipped with the project.
pub const STUDENT_TEMPLATE: &str = include_str!("../../../prompts/student/dcon.txt");

#[derive(Subcommand)]
pub enum DistilCmd {
    /// Records (student prompt, expert answer) at every decision of train suites.
    Collect {
        /// Train suites (comma-separated), e.g. objnav-train,vln-train,ddn-train. Val and
        /// template suites are refused.
        #[arg(long, value_delimiter = ',', required = true)]
        suites: Vec<String>,
        /// Suite generation seeds (comma-separated): more seeds, more episodes.
        #[arg(long, value_delimiter = ',', default_value = "2024")]
        seeds: Vec<u64>,
        /// Output JSON Lines (appended to).
        #[arg(long)]
        out: PathBuf,
        /// DAgger: a backend (the distilled model) that drives decisions with probability
        /// 1 - beta; the expert's answer is recorded either way.
        #[arg(long)]
        student: Option<PathBuf>,
        #[arg(long, default_value_t = 0.5)]
        beta: f64,
        /// The student prompt template (placeholders as prompts/dcon.txt);
        /// prompts/student/dcon.txt when omitted.
        #[arg(long)]
        template: Option<PathBuf>,
        /// discrete or continuous.
        #[arg(long, default_value = "discrete")]
        robot: String,
        /// Simulator config; config/sim/objectnav.toml's values when omitted.
        #[arg(long)]
        sim_config: Option<PathBuf>,
        /// At most this many episodes per suite.
        #[arg(long)]
        max_episodes: Option<usize>,
    },
    /// Trains a LoRA adapter on collected records for a local backend.
    Train {
        /// Records from `distil collect` (repeatable).
        #[arg(long, required = true)]
        data: Vec<PathBuf>,
        /// The local backend file the adapter is for (its model, chat template, tokenizer).
        #[arg(long)]
        backend: PathBuf,
        /// `[lora]` and `[train]` (config/distil/gemma3-270m.toml when omitted).
        #[arg(long)]
        train_config: Option<PathBuf>,
        /// The adapter to write (f16 safetensors); checkpoints go to NAME.ckpt/.
        #[arg(long)]
        out: PathBuf,
        /// Continue from the checkpoint in NAME.ckpt/.
        #[arg(long)]
        resume: bool,
        /// The student prompt template the records were made with (shipped in the adapter).
        #[arg(long)]
        template: Option<PathBuf>,
        /// No DCoN action takes more than this share of the examples: the most frequent ones
        /// (Explore, three quarters of the expert's decisions) are subsampled, seeded, so the
        /// rare decisions that end episodes (Approach the goal, Flag) are not drowned out.
        #[arg(long, default_value_t = 0.4)]
        max_share: f64,
    },
}

/// One collected decision.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Record {
    pub suite: String,
    pub episode: String,
    /// Which planner's answer moved the robot: `expert` or `student`.
    pub driver: String,
    /// The student prompt.
    pub prompt: String,
    /// The expert's answer (DCoN JSON).
    pub answer: serde_json::Value,
}

/// The expert, recording its answers, and the student that may drive instead.
struct Collector {
    expert: ExpertPlanner,
    student: Option<Box<dyn Planner>>,
    beta: f64,
    rng: u64,
    template: String,
    /// The suite now running (set between suites by the collect loop).
    suite: Rc<RefCell<String>>,
    episode: String,
    records: Rc<RefCell<Vec<Record>>>,
}

impl Collector {
    fn student_drives(&mut self) -> bool {
        if self.student.is_none() {
            return false;
        }
        self.rng ^= self.rng << 13;
        self.rng ^= self.rng >> 7;
        self.rng ^= self.rng << 17;
        ((self.rng >> 11) as f64 / (1u64 << 53) as f64) >= self.beta
    }
}

impl Planner for Collector {
    fn name(&self) -> String {
        "expert".into()
    }
    fn privileged(&self) -> bool {
        true
    }
    fn set_goal(&mut self, goal: &EpisodeGoal) {
        self.episode = goal.episode.clone();
        self.expert.set_goal(goal);
    }
    fn reset(&mut self, instruction: &str) {
        self.expert.reset(instruction);
        if let Some(s) = &mut self.student {
            s.reset(instruction);
        }
    }
    fn answer(&mut self, req: &DecisionRequest, prompt: &str) -> Result<String, PlannerError> {
        let e = self.expert.answer(req, prompt)?;
        let student = self.student_drives();
        self.records.borrow_mut().push(Record {
            suite: self.suite.borrow().clone(),
            episode: self.episode.clone(),
            driver: if student { "student" } else { "expert" }.into(),
            prompt: req.render(&self.template),
            answer: serde_json::from_str(&e).unwrap_or(serde_json::Value::String(e.clone())),
        });
        match (&mut self.student, student) {
            (Some(s), true) => s.answer(req, prompt),
            _ => Ok(e),
        }
    }
}

fn read_template(file: Option<&Path>) -> Result<String> {
    match file {
        Some(f) => {
            let t = std::fs::read_to_string(f)
                .with_context(|| format!("cannot read the student template {}", f.display()))?;
            for p in [
                "{instruction}",
                "{previous_plan}",
                "{observed}",
                "{actions}",
            ] {
                anyhow::ensure!(t.contains(p), "{} lacks the placeholder {p}", f.display());
            }
            Ok(t)
        }
        None => Ok(STUDENT_TEMPLATE.to_string()),
    }
}

#[allow(clippy::too_many_arguments)]
fn collect(
    suites: &[String],
    seeds: &[u64],
    out: &Path,
    student: Option<&Path>,
    beta: f64,
    template: Option<&Path>,
    robot: &str,
    sim_config: Option<&Path>,
    max_episodes: Option<usize>,
    agent: &AgentConfig,
) -> Result<()> {
    let template = read_template(template)?;
    let sim = super::sim::load_sim_config(sim_config)?;
    let mode = super::sim::parse_robot(robot)?;
    // Every suite is generated and checked before anything runs.
    let mut plan = Vec::new();
    for name in suites {
        for &seed in seeds {
            let mut s = instructnav_sim::Suite::generate(name, seed, &sim)?;
            anyhow::ensure!(
                s.split == Split::Train,
                "distil collect records train suites only: {name} is of the {} family (tune on \
                 train, report val)",
                s.split.name()
            );
            if let Some(n) = max_episodes {
                s.episodes.truncate(n);
            }
            plan.push(s);
        }
    }
    let student = match student {
        Some(f) => {
            let b = instructnav_models::build_backend(f)?;
            Some(Box::new(instructnav_agent::dcon::planner::LlmPlanner::new(
                b, "student",
            )) as Box<dyn Planner>)
        }
        None => None,
    };
    let records = Rc::new(RefCell::new(Vec::new()));
    let current = Rc::new(RefCell::new(String::new()));
    let collector = Collector {
        expert: ExpertPlanner::default(),
        student,
        beta,
        rng: 0x2545_f491_4f6c_dd1d,
        template,
        suite: Rc::clone(&current),
        episode: String::new(),
        records: Rc::clone(&records),
    };
    let cfg = instructnav_agent::io::sim::agent_config_for(&sim, agent);
    let mut policy = AgentPolicy::new(
        &cfg,
        Box::new(collector),
        IntuitionSource::None,
        Ablation::default(),
        MapPictures::None,
        None,
    )?;
    let mut file = std::io::BufWriter::new(
        std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(out)
            .with_context(|| format!("cannot write {}", out.display()))?,
    );
    let total: usize = plan.iter().map(|s| s.episodes.len()).sum();
    let bar = ProgressBar::new(total as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} episodes  {msg}  ETA {eta}")
            .expect("valid template"),
    );
    let mut cache = HouseCache::default();
    let (mut n, mut ok) = (0usize, 0usize);
    for suite in &plan {
        *current.borrow_mut() = suite.suite.clone();
        let (_, summary) = run_suite(suite, &mut policy, mode, &sim, &mut cache, |r| {
            ok += r.success as usize;
            bar.inc(1);
        })?;
        // The runtime's own decision records are not needed here.
        policy.records_mut().clear();
        let recs: Vec<Record> = records.borrow_mut().drain(..).collect();
        for r in &recs {
            writeln!(file, "{}", serde_json::to_string(r)?)
                .with_context(|| format!("cannot write {}", out.display()))?;
        }
        file.flush()
            .with_context(|| format!("cannot write {}", out.display()))?;
        n += recs.len();
        bar.set_message(format!("{n} decisions"));
        tracing::info!(
            "{} (seed {}): {} decisions, SR {:.3}",
            suite.suite,
            suite.seed,
            recs.len(),
            summary.sr
        );
    }
    bar.finish_and_clear();
    println!(
        "distil collect: {n} decisions from {total} episodes ({ok} reached the goal) appended to {}",
        out.display()
    );
    Ok(())
}

/// Reads records, skipping (and naming) malformed lines.
pub fn read_records(files: &[PathBuf]) -> Result<Vec<Record>> {
    let mut out = Vec::new();
    for f in files {
        let text =
            std::fs::read_to_string(f).with_context(|| format!("cannot read {}", f.display()))?;
        for (i, line) in text.lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            match serde_json::from_str::<Record>(line) {
                Ok(r) => out.push(r),
                Err(e) => tracing::warn!("{}:{}: skipped, not a record: {e}", f.display(), i + 1),
            }
        }
    }
    Ok(out)
}

/// At most `max_share` of the records per answer action: an over-represented action keeps an
/// evenly spread subset of its records (every `n / keep`-th, in the original order), so the
/// other actions' records are all kept.
pub fn balance(records: &[Record], max_share: f64) -> Vec<Record> {
    let action = |r: &Record| r.answer.get("Action").map(|a| a.to_string());
    let mut counts = std::collections::HashMap::new();
    for r in records {
        *counts.entry(action(r)).or_insert(0usize) += 1;
    }
    let share = max_share.clamp(0.01, 1.0);
    let mut seen: std::collections::HashMap<Option<String>, usize> = Default::default();
    let mut out = Vec::new();
    for r in records {
        let a = action(r);
        let n = counts[&a];
        // keep / (keep + others) = share.
        let others = records.len() - n;
        let keep = if share >= 1.0 {
            n
        } else {
            ((share / (1.0 - share) * others as f64).ceil() as usize).clamp(1, n)
        };
        let k = seen.entry(a).or_insert(0);
        *k += 1;
        if (*k * keep) / n != ((*k - 1) * keep) / n {
            out.push(r.clone());
        }
    }
    out
}

/// The DCoN answer's fields in the order the constrained decoder emits them.
pub const ANSWER_KEYS: [&str; 4] = ["Reason", "Action", "Landmark", "Flag"];

fn ordered(answer: &serde_json::Value) -> Option<Vec<(&'static str, serde_json::Value)>> {
    ANSWER_KEYS
        .iter()
        .map(|k| answer.get(*k).map(|v| (*k, v.clone())))
        .collect()
}

#[cfg(not(feature = "local-models"))]
fn train(
    _data: &[PathBuf],
    _backend_file: &Path,
    _train_config: Option<&Path>,
    _out: &Path,
    _resume: bool,
    _template: Option<&Path>,
    _max_share: f64,
) -> Result<()> {
    anyhow::bail!("distil train needs the `local-models` feature (candle)")
}

#[cfg(feature = "local-models")]
fn train(
    data: &[PathBuf],
    backend_file: &Path,
    train_config: Option<&Path>,
    out: &Path,
    resume: bool,
    template: Option<&Path>,
    max_share: f64,
) -> Result<()> {
    use instructnav_models::local::trainer::{self, TrainConfig};
    let tc: TrainConfig = match train_config {
        Some(f) => {
            let t = std::fs::read_to_string(f)
                .with_context(|| format!("cannot read {}", f.display()))?;
            toml::from_str(&t).with_context(|| format!("{}", f.display()))?
        }
        None => toml::from_str(include_str!("../../../config/distil/gemma3-270m.toml"))
            .context("config/distil/gemma3-270m.toml")?,
    };
    let template = read_template(template)?;
    let bc = instructnav_models::config::BackendConfig::load(backend_file)?;
    let local = bc
        .local
        .with_context(|| format!("{}: not a local backend ([local])", backend_file.display()))?
        .relative_to(backend_file);
    anyhow::ensure!(
        local.adapter.is_none(),
        "{}: train against the base model's backend file (this one merges an adapter already)",
        backend_file.display()
    );
    let model_path = local.model.clone();
    let context = local.context;
    let backend = instructnav_models::local::LocalBackend::load(local, backend_file)?;
    let all = read_records(data)?;
    let records = balance(&all, max_share);
    let mut seen = std::collections::HashSet::new();
    let mut examples = Vec::new();
    let mut bad = 0usize;
    for r in &records {
        let Some(pairs) = ordered(&r.answer) else {
            bad += 1;
            continue;
        };
        if !seen.insert((r.prompt.clone(), r.answer.to_string())) {
            continue;
        }
        let (prompt, answer) = backend.training_ids(&r.prompt, &pairs)?;
        examples.push(trainer::Example { prompt, answer });
    }
    if bad > 0 {
        tracing::warn!(
            "{bad} records lack one of {}: skipped",
            ANSWER_KEYS.join(", ")
        );
    }
    anyhow::ensure!(!examples.is_empty(), "no usable records in {:?}", data);
    drop(backend);
    let ckpt = trainer::checkpoint_dir(out);
    let from = if resume {
        trainer::checkpoint_adapter(&ckpt)?
    } else {
        None
    };
    let model = instructnav_models::local::train::TrainModel::load(
        &model_path,
        &tc.lora,
        context,
        tc.train.seed,
        from.as_ref(),
    )?;
    let tokens: usize = examples
        .iter()
        .map(|e| e.prompt.len() + e.answer.len())
        .sum();
    eprintln!(
        "distil train: {} distinct examples of {} records ({} kept by --max-share {max_share}; {:.0} tokens each on average), {} trained values (rank {}, {} from layer {})",
        examples.len(),
        all.len(),
        records.len(),
        tokens as f64 / examples.len() as f64,
        model.trained_params(),
        tc.lora.rank,
        tc.lora.targets.join(", "),
        tc.lora.first_layer
    );
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:30} {pos}/{len} steps  loss {msg}  {elapsed_precise} ETA {eta}",
        )
        .expect("valid template"),
    );
    let trained_on = format!(
        "{} examples from {}",
        examples.len(),
        data.iter()
            .map(|d| d.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    let (adapter, summary) = trainer::train(
        &model,
        &examples,
        &tc.train,
        &ckpt,
        resume,
        Some(template),
        &trained_on,
        |p| {
            let msg = format!(
                "{:.4}  {:.0} tok/s  {:.2} ex/s",
                p.loss, p.tokens_per_s, p.examples_per_s
            );
            if bar.is_hidden() {
                // Not a terminal (a log file): a line every 10 steps instead of the bar.
                if p.step % 10 == 0 || p.step == p.steps {
                    eprintln!("distil train: step {}/{}  loss {msg}", p.step, p.steps);
                }
            } else {
                bar.set_length(p.steps);
                bar.set_position(p.step);
                bar.set_message(msg);
            }
        },
    )?;
    bar.finish_and_clear();
    adapter.save(out)?;
    let rss = instructnav_agent::io::process::peak_rss_mib().unwrap_or(f64::NAN);
    println!(
        "distil train: {} steps, loss {:.4} -> {:.4}, {:.2} examples/s, {:.0} tokens/s, peak RSS {rss:.0} MiB; adapter {}",
        summary.steps,
        summary.first_loss,
        summary.last_loss,
        summary.examples_per_s,
        summary.tokens_per_s,
        out.display()
    );
    Ok(())
}

pub fn distil_cmd(what: &DistilCmd, agent: impl Fn() -> Result<AgentConfig>) -> Result<()> {
    match what {
        DistilCmd::Collect {
            suites,
            seeds,
            out,
            student,
            beta,
            template,
            robot,
            sim_config,
            max_episodes,
        } => collect(
            suites,
            seeds,
            out,
            student.as_deref(),
            *beta,
            template.as_deref(),
            robot,
            sim_config.as_deref(),
            *max_episodes,
            &agent()?,
        ),
        DistilCmd::Train {
            data,
            backend,
            train_config,
            out,
            resume,
            template,
            max_share,
        } => train(
            data,
            backend,
            train_config.as_deref(),
            out,
            *resume,
            template.as_deref(),
            *max_share,
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(action: &str, k: usize) -> Record {
        Record {
            suite: "s".into(),
            episode: format!("e{k}"),
            driver: "expert".into(),
            prompt: format!("p{k}"),
            answer: serde_json::json!({"Reason": "", "Action": action, "Landmark": "", "Flag": false}),
        }
    }

    #[test]
    fn balance_caps_the_most_frequent_action() {
        let mut rs: Vec<Record> = (0..90).map(|k| rec("Explore", k)).collect();
        rs.extend((90..100).map(|k| rec("Approach", k)));
        let b = balance(&rs, 0.5);
        let explore = b.iter().filter(|r| r.answer["Action"] == "Explore").count();
        assert_eq!(explore, 10, "as many as the others at a share of 0.5");
        assert_eq!(b.len() - explore, 10, "every rarer record is kept");
        // Spread over the file, not its first records.
        assert!(b.iter().any(|r| r.episode == "e89"));
        assert_eq!(balance(&rs, 1.0).len(), 100);
    }
}
