//! A bench plan (`bench/*.toml`): the matrix suites × seeds × planners × intuition sources ×
//! ablations × perception modes, expanded into cells that all run the same episodes of a suite, so
//! every comparison between two rows is paired.
//!
//! ```toml
//! table = "table1"                       # the report's layout: table1, table4 or table5
//! sim_config = "../config/sim/small.toml" # relative to the plan
//! suites = ["objnav-val", "vln-val", "ddn-val"]
//! seeds = [2024]
//! robot = "discrete"                      # or "continuous"
//! perception = ["auto"]                   # auto, gt, detector
//! ablations = [[], ["dcon"]]              # each a --without list
//! limit = 0                               # the first N episodes of each suite (0: all)
//! camera_hz = 10.0                        # continuous robot's camera (default: sim config's)
//!
//! [[planner]]
//! name = "heuristic"                      # the row's label
//! dcon = "heuristic"                      # or oracle, local, remote, cassette (+ backend)
//! embedder = "../models/weights/all-minilm-l6-v2"
//!
//! [[planner]]
//! name = "random"
//! policy = "random"                       # a baseline instead of the agent
//!
//! [[intuition]]
//! name = "none"
//! source = "none"                         # or oracle, local, remote, cassette (+ backend)
//! ```
//!
//! Everything is checked before anything runs ([`Plan::load`]): unknown keys, suites, policies,
//! sources and ablations, and backend files that do not parse, are errors naming the plan file and
//! the key. A backend whose API key variable is not set is not an error: its cells are skipped with
//! one line each ([`Cell::skip`]).

use crate::cli::planner::{DCON, INTUITION_SOURCES, MODEL_KINDS};
use crate::cli::sim::{parse_robot, ABLATIONS, BASELINES};
use anyhow::{Context, Result};
use instructnav_models::config::{BackendConfig, Price};
use instructnav_sim::detector::PerceptionMode;
use instructnav_sim::policy::RobotMode;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct PlanFile {
    table: String,
    #[serde(default)]
    title: Option<String>,
    #[serde(default)]
    sim_config: Option<PathBuf>,
    suites: Vec<String>,
    #[serde(default = "default_seeds")]
    seeds: Vec<u64>,
    #[serde(default = "default_robot")]
    robot: String,
    #[serde(default = "default_perception")]
    perception: Vec<String>,
    #[serde(default = "default_ablations")]
    ablations: Vec<Vec<String>>,
    #[serde(default)]
    limit: usize,
    /// Camera frames per second on the continuous robot, over the sim config's `[camera]
    /// rate_hz`.
    camera_hz: Option<f32>,
    planner: Vec<PlannerSpec>,
    #[serde(default = "default_intuition")]
    intuition: Vec<IntuitionSpec>,
}

fn default_seeds() -> Vec<u64> {
    vec![2024]
}
fn default_robot() -> String {
    "discrete".into()
}
fn default_perception() -> Vec<String> {
    vec!["auto".into()]
}
fn default_ablations() -> Vec<Vec<String>> {
    vec![vec![]]
}
fn default_intuition() -> Vec<IntuitionSpec> {
    vec![IntuitionSpec {
        name: "none".into(),
        source: "none".into(),
        backend: None,
        views: instructnav_agent::intuition::DEFAULT_SHOWN,
    }]
}

/// A `[[planner]]` row: a baseline policy, or the agent with a DCoN planner.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PlannerSpec {
    pub name: String,
    #[serde(default)]
    pub policy: Option<String>,
    #[serde(default)]
    pub dcon: Option<String>,
    #[serde(default)]
    pub backend: Option<PathBuf>,
    #[serde(default)]
    pub embedder: Option<PathBuf>,
}

/// An `[[intuition]]` row: where the intuition map's direction comes from.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct IntuitionSpec {
    pub name: String,
    pub source: String,
    #[serde(default)]
    pub backend: Option<PathBuf>,
    #[serde(default = "default_views")]
    pub views: usize,
}

fn default_views() -> usize {
    instructnav_agent::intuition::DEFAULT_SHOWN
}

/// What a backend file means for the cells that use it, read once per file.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BackendCheck {
    /// Why it cannot run here (its key variable is unset), if so.
    pub skip: Option<String>,
    pub price: Option<Price>,
}

/// One configuration that runs every episode of its suite.
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    /// Stable across runs and shards: `suite/s<seed>/<planner>/<intuition>/<ablation>/<perception>`.
    pub id: String,
    pub suite: String,
    pub seed: u64,
    pub planner: PlannerSpec,
    pub intuition: IntuitionSpec,
    pub without: Vec<String>,
    pub perception: PerceptionMode,
    pub robot: RobotMode,
    /// Why it cannot run here (a backend's key variable is unset), if so.
    pub skip: Option<String>,
    /// Prices from the backend files, for the cost estimate.
    pub price: Vec<(PathBuf, Price)>,
}

impl Cell {
    /// The row label within its suite: planner, then intuition, ablation and perception when not
    /// the default (so the report never pools two perception modes into one row).
    pub fn row(&self) -> String {
        let mut s = self.planner.name.clone();
        if self.intuition.source != "none" {
            s += &format!(" + {}", self.intuition.name);
        }
        if !self.without.is_empty() {
            s += &format!(" w/o {}", self.without.join(", "));
        }
        if self.perception != PerceptionMode::Auto {
            s += &format!(", {} perception", self.perception.name());
        }
        s
    }
}

/// A checked plan.
#[derive(Debug, Clone)]
pub struct Plan {
    pub file: PathBuf,
    pub table: String,
    pub title: String,
    pub sim_config: Option<PathBuf>,
    pub limit: usize,
    /// `camera_hz`: overrides the sim config's camera rate.
    pub camera_hz: Option<f32>,
    pub cells: Vec<Cell>,
}

const TABLES: [&str; 3] = ["table1", "table4", "table5"];

impl Plan {
    /// Reads and checks `file`; paths in it are made relative to its directory.
    pub fn load(file: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(file)
            .with_context(|| format!("cannot read plan {}", file.display()))?;
        let p: PlanFile = toml::from_str(&text)
            .map_err(|e| anyhow::anyhow!("invalid plan {}: {e}", file.display()))?;
        let dir = file.parent().unwrap_or(Path::new("."));
        let bad =
            |key: &str, msg: String| anyhow::anyhow!("{}: key `{key}`: {msg}", file.display());
        let one_of = |key: &str, v: &str, allowed: &[&str]| -> Result<()> {
            if allowed.contains(&v) {
                Ok(())
            } else {
                Err(bad(
                    key,
                    format!("unknown `{v}` (expected one of {})", allowed.join(", ")),
                ))
            }
        };
        one_of("table", &p.table, &TABLES)?;
        let robot = parse_robot(&p.robot).map_err(|e| bad("robot", e.to_string()))?;
        if p.suites.is_empty() || p.planner.is_empty() {
            return Err(bad(
                "suites / planner",
                "a plan needs a suite and a planner".into(),
            ));
        }
        for s in &p.suites {
            one_of("suites", s, &instructnav_sim::episodes::SUITES)?;
        }
        let perception = p
            .perception
            .iter()
            .map(|m| {
                PerceptionMode::parse(m).ok_or_else(|| {
                    bad(
                        "perception",
                        format!("unknown `{m}` (expected auto, gt or detector)"),
                    )
                })
            })
            .collect::<Result<Vec<_>>>()?;
        for a in p.ablations.iter().flatten() {
            one_of("ablations", a, &ABLATIONS)?;
        }
        if let Some(hz) = p.camera_hz {
            instructnav_sim::config::CameraSpec::check_rate(hz).map_err(|e| bad("camera_hz", e))?;
        }
        // Every backend file is read once, here, and its problems named by the key that names it.
        let mut backends: HashMap<PathBuf, BackendCheck> = HashMap::new();
        let mut check_backend = |key: &str, b: &mut Option<PathBuf>| -> Result<()> {
            resolve(dir, b);
            let Some(b) = b else { return Ok(()) };
            if !backends.contains_key(b.as_path()) {
                let cfg = BackendConfig::load(b).map_err(|e| bad(key, e.to_string()))?;
                // A missing key first (no point probing a server we may not talk to), then
                // whether anything answers at the endpoint (a local server not started).
                let skip = cfg
                    .missing_key()
                    .map(|var| format!("{} needs the environment variable {var}", b.display()))
                    .or_else(|| {
                        cfg.unreachable(std::time::Duration::from_secs(3))
                            .map(|why| format!("{}: {why}", b.display()))
                    });
                backends.insert(
                    b.clone(),
                    BackendCheck {
                        skip,
                        price: cfg.price,
                    },
                );
            }
            Ok(())
        };
        let mut names = std::collections::HashSet::new();
        let mut planners = p.planner.clone();
        for (i, pl) in planners.iter_mut().enumerate() {
            let key = format!("planner[{i}]");
            if !names.insert(pl.name.clone()) {
                return Err(bad(&key, format!("the name `{}` is used twice", pl.name)));
            }
            if let Some(pol) = &pl.policy {
                if pl.dcon.is_some() {
                    return Err(bad(
                        &key,
                        "give policy (a baseline) or dcon (the agent), not both".into(),
                    ));
                }
                one_of(&format!("{key}.policy"), pol, &BASELINES)?;
            } else {
                let d = pl.dcon.get_or_insert_with(|| "heuristic".into()).clone();
                one_of(&format!("{key}.dcon"), &d, &DCON)?;
                if MODEL_KINDS.contains(&d.as_str()) && pl.backend.is_none() {
                    return Err(bad(
                        &format!("{key}.backend"),
                        format!("dcon = \"{d}\" needs a backend file"),
                    ));
                }
            }
            check_backend(&format!("{key}.backend"), &mut pl.backend)?;
            resolve(dir, &mut pl.embedder);
            if let Some(e) = pl.embedder.as_ref().filter(|e| !e.is_dir()) {
                return Err(bad(
                    &format!("{key}.embedder"),
                    format!(
                        "{} is not a directory (run models/fetch-weights)",
                        e.display()
                    ),
                ));
            }
        }
        let mut intuitions = p.intuition.clone();
        for (i, it) in intuitions.iter_mut().enumerate() {
            let key = format!("intuition[{i}]");
            one_of(&format!("{key}.source"), &it.source, &INTUITION_SOURCES)?;
            if MODEL_KINDS.contains(&it.source.as_str()) && it.backend.is_none() {
                return Err(bad(
                    &format!("{key}.backend"),
                    format!("source = \"{}\" needs a backend file", it.source),
                ));
            }
            instructnav_agent::intuition::ViewSet::new(it.views)
                .map_err(|e| bad(&format!("{key}.views"), e.to_string()))?;
            check_backend(&format!("{key}.backend"), &mut it.backend)?;
        }
        let mut sim_config = p.sim_config.clone();
        resolve(dir, &mut sim_config);
        // The agent runs every intuition x ablation x perception combination; a baseline takes no
        // model and no ablation: one cell per suite and seed, with the first perception mode.
        let agent_variants: Vec<(&IntuitionSpec, &Vec<String>, PerceptionMode)> = intuitions
            .iter()
            .flat_map(|it| p.ablations.iter().map(move |w| (it, w)))
            .flat_map(|(it, w)| perception.iter().map(move |&m| (it, w, m)))
            .collect();
        let (none, no_ablation) = (default_intuition().remove(0), Vec::new());
        let baseline_variant = [(&none, &no_ablation, perception[0])];
        let mut cells = Vec::new();
        for suite in &p.suites {
            for &seed in &p.seeds {
                for pl in &planners {
                    let variants: &[_] = if pl.policy.is_some() {
                        &baseline_variant
                    } else {
                        &agent_variants
                    };
                    for &(it, without, perception) in variants {
                        let ablation = if without.is_empty() {
                            "full".to_string()
                        } else {
                            format!("wo-{}", without.join("+"))
                        };
                        let id = format!(
                            "{suite}/s{seed}/{}/{}/{ablation}/{}",
                            pl.name,
                            it.name,
                            perception.name()
                        );
                        let checks: Vec<(&PathBuf, &BackendCheck)> = [&pl.backend, &it.backend]
                            .into_iter()
                            .flatten()
                            .map(|b| (b, &backends[b]))
                            .collect();
                        cells.push(Cell {
                            skip: checks.iter().find_map(|(_, c)| {
                                c.skip.as_ref().map(|why| format!("skipped {id}: {why}"))
                            }),
                            price: checks
                                .iter()
                                .filter_map(|(b, c)| c.price.map(|p| ((*b).clone(), p)))
                                .collect(),
                            id,
                            suite: suite.clone(),
                            seed,
                            planner: pl.clone(),
                            intuition: it.clone(),
                            without: without.clone(),
                            perception,
                            robot,
                        });
                    }
                }
            }
        }
        Ok(Plan {
            file: file.to_path_buf(),
            title: p.title.clone().unwrap_or_else(|| p.table.clone()),
            table: p.table,
            sim_config,
            limit: p.limit,
            camera_hz: p.camera_hz,
            cells,
        })
    }
}

fn resolve(dir: &Path, p: &mut Option<PathBuf>) {
    if let Some(x) = p {
        if x.is_relative() {
            *x = dir.join(&*x);
        }
    }
}

/// `I/N` of `--shard`, or the array index of a Slurm array / Kubernetes Indexed Job.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// `--shard I/N`; without it `SLURM_ARRAY_TASK_ID` (with `SLURM_ARRAY_TASK_COUNT`) or
    /// `JOB_COMPLETION_INDEX` (with `INSTRUCTNAV_SHARDS`, as a Kubernetes Indexed Job has no count
    /// variable of its own) when set; else the whole plan.
    pub fn pick(arg: Option<&str>, env: impl Fn(&str) -> Option<String>) -> Result<Self> {
        if let Some(a) = arg {
            return Self::parse(a);
        }
        let from = |index: &str, count: &str| -> Option<Result<Shard>> {
            let i = env(index)?;
            Some(match env(count) {
                Some(n) => Self::parse(&format!("{}/{}", i.trim(), n.trim()))
                    .with_context(|| format!("from {index} and {count}")),
                None => Err(anyhow::anyhow!("{index} is set but {count} is not")),
            })
        };
        from("SLURM_ARRAY_TASK_ID", "SLURM_ARRAY_TASK_COUNT")
            .or_else(|| from("JOB_COMPLETION_INDEX", "INSTRUCTNAV_SHARDS"))
            .unwrap_or(Ok(Self::ALL))
    }

    pub fn parse(s: &str) -> Result<Self> {
        let (i, n) = s
            .split_once('/')
            .with_context(|| format!("--shard `{s}`: expected I/N, e.g. 0/4"))?;
        let (index, count): (usize, usize) = (
            i.trim()
                .parse()
                .with_context(|| format!("--shard `{s}`: bad index"))?,
            n.trim()
                .parse()
                .with_context(|| format!("--shard `{s}`: bad count"))?,
        );
        if count == 0 || index >= count {
            anyhow::bail!("--shard `{s}`: need 0 <= I < N");
        }
        Ok(Shard { index, count })
    }

    /// Whether the `k`-th work item of the plan (cells in order, episodes in suite order) is ours.
    pub fn owns(&self, k: usize) -> bool {
        k % self.count == self.index
    }

    /// The results file of this shard in the output directory.
    pub fn results_file(&self, out: &Path) -> PathBuf {
        if self.count == 1 {
            out.join("results.jsonl")
        } else {
            out.join(format!("results-{}-of-{}.jsonl", self.index, self.count))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, text: &str) -> PathBuf {
        let f = dir.join("plan.toml");
        std::fs::write(&f, text).unwrap();
        f
    }

    const BASE: &str = r#"
table = "table4"
suites = ["objnav-mini", "vln-mini"]
ablations = [[], ["dcon"], ["semantic", "action"]]
[[planner]]
name = "heuristic"
dcon = "heuristic"
[[planner]]
name = "random"
policy = "random"
"#;

    #[test]
    fn expands_the_matrix_with_one_baseline_cell_per_suite() {
        let dir = tempfile::tempdir().unwrap();
        let plan = Plan::load(&write(dir.path(), BASE)).unwrap();
        // 2 suites x (3 ablations of the agent + 1 baseline).
        assert_eq!(plan.cells.len(), 8);
        let ids: Vec<&str> = plan.cells.iter().map(|c| c.id.as_str()).collect();
        assert!(ids.contains(&"objnav-mini/s2024/heuristic/none/wo-semantic+action/auto"));
        assert!(ids.contains(&"vln-mini/s2024/random/none/full/auto"));
        let unique: std::collections::HashSet<_> = ids.iter().collect();
        assert_eq!(unique.len(), ids.len());
        assert_eq!(plan.cells[1].row(), "heuristic w/o dcon");
    }

    /// Two perception modes in one plan are two rows of the agent, never pooled into one; a
    /// baseline, which perceives nothing, runs once.
    #[test]
    fn perception_modes_are_rows_of_their_own() {
        let dir = tempfile::tempdir().unwrap();
        let text = BASE.replace(
            "ablations = [[], [\"dcon\"], [\"semantic\", \"action\"]]",
            "perception = [\"auto\", \"gt\"]",
        );
        let plan = Plan::load(&write(dir.path(), &text)).unwrap();
        let rows: std::collections::BTreeSet<String> = plan
            .cells
            .iter()
            .filter(|c| c.suite == "objnav-mini")
            .map(|c| c.row())
            .collect();
        let want = ["heuristic", "heuristic, gt perception", "random"];
        assert_eq!(rows, want.iter().map(|s| s.to_string()).collect());
    }

    #[test]
    fn bad_plans_are_refused_naming_file_and_key() {
        let dir = tempfile::tempdir().unwrap();
        for (edit, key) in [
            (BASE.replace("objnav-mini\"", "objnav-nope\""), "suites"),
            (format!("camera_hz = 0.0\n{BASE}"), "camera_hz"),
            (BASE.replace("[\"dcon\"]", "[\"dcoon\"]"), "ablations"),
            (
                BASE.replace("policy = \"random\"", "policy = \"rnd\""),
                "planner[1].policy",
            ),
            (
                BASE.replace("dcon = \"heuristic\"", "dcon = \"remote\""),
                "planner[0].backend",
            ),
            (BASE.replace("table4", "table9"), "table"),
            (format!("{BASE}\nbogus = 1\n"), "bogus"),
        ] {
            let f = write(dir.path(), &edit);
            let msg = format!("{:#}", Plan::load(&f).unwrap_err());
            assert!(
                msg.contains("plan.toml") && msg.contains(key),
                "{key}: {msg}"
            );
        }
        let f = write(
            dir.path(),
            &BASE.replace(
                "dcon = \"heuristic\"",
                "dcon = \"remote\"\nbackend = \"nope.toml\"",
            ),
        );
        let msg = format!("{:#}", Plan::load(&f).unwrap_err());
        assert!(msg.contains("nope.toml"), "{msg}");
    }

    #[test]
    fn a_missing_key_skips_the_cell_not_the_plan() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(
            dir.path().join("gpt.toml"),
            "kind = \"remote\"\n[remote]\nflavour = \"openai\"\nbase_url = \"http://127.0.0.1:9/v1\"\nmodel = \"m\"\napi_key_env = \"INSTRUCTNAV_BENCH_NO_SUCH_KEY\"\n",
        )
        .unwrap();
        let text = BASE.replace(
            "name = \"random\"\npolicy = \"random\"",
            "name = \"gpt\"\ndcon = \"remote\"\nbackend = \"gpt.toml\"",
        );
        let plan = Plan::load(&write(dir.path(), &text)).unwrap();
        let skipped: Vec<_> = plan.cells.iter().filter_map(|c| c.skip.as_ref()).collect();
        assert_eq!(skipped.len(), 6, "every gpt cell, and only those");
        assert!(skipped[0].contains("INSTRUCTNAV_BENCH_NO_SUCH_KEY"));
    }

    /// A keyless local server that is not running skips its cells with the address; once it
    /// listens, the same plan runs them.
    #[test]
    fn a_server_not_started_skips_the_cell() {
        let dir = tempfile::tempdir().unwrap();
        let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let port = listener.local_addr().unwrap().port();
        std::fs::write(
            dir.path().join("llama.toml"),
            format!("kind = \"remote\"\n[remote]\nflavour = \"openai\"\nbase_url = \"http://127.0.0.1:{port}/v1\"\nmodel = \"local\"\n"),
        )
        .unwrap();
        let text = BASE.replace(
            "name = \"random\"\npolicy = \"random\"",
            "name = \"llama.cpp\"\ndcon = \"remote\"\nbackend = \"llama.toml\"",
        );
        let file = write(dir.path(), &text);
        assert!(Plan::load(&file)
            .unwrap()
            .cells
            .iter()
            .all(|c| c.skip.is_none()));
        drop(listener);
        let plan = Plan::load(&file).unwrap();
        let skipped: Vec<_> = plan.cells.iter().filter_map(|c| c.skip.as_ref()).collect();
        assert_eq!(skipped.len(), 6, "{skipped:?}");
        assert!(
            skipped[0].contains(&format!("127.0.0.1:{port}")),
            "{}",
            skipped[0]
        );
    }

    #[test]
    fn shards_from_flags_and_array_variables() {
        let none = |_: &str| None;
        assert_eq!(Shard::pick(None, none).unwrap(), Shard::ALL);
        assert_eq!(
            Shard::pick(Some("2/4"), none).unwrap(),
            Shard { index: 2, count: 4 }
        );
        assert!(Shard::parse("4/4").is_err() && Shard::parse("x").is_err());
        let slurm = |k: &str| match k {
            "SLURM_ARRAY_TASK_ID" => Some("1".to_string()),
            "SLURM_ARRAY_TASK_COUNT" => Some("3".to_string()),
            _ => None,
        };
        assert_eq!(
            Shard::pick(None, slurm).unwrap(),
            Shard { index: 1, count: 3 }
        );
        let k8s = |k: &str| (k == "JOB_COMPLETION_INDEX").then(|| "0".to_string());
        assert!(
            Shard::pick(None, k8s).is_err(),
            "an index without a count is an error"
        );
        let s = Shard { index: 1, count: 4 };
        assert_eq!(
            (0..12).filter(|&k| s.owns(k)).collect::<Vec<_>>(),
            vec![1, 5, 9]
        );
    }
}
