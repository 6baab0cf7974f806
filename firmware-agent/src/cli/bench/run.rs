//! `instructnav bench run`: every cell of a plan over its suite's episodes, in parallel, one JSON line
//! per episode appended as it finishes.
//!
//! Work items are (cell, episode) pairs numbered in plan order; a shard `I/N` takes the items with
//! `k mod N = I`, so shards share nothing but the plan. Each worker thread builds the policy of the
//! cell it is on (its own agent, map arenas and house cache) and keeps it while the next item is
//! of the same cell. Models are shared through [`Shared`]: one local model per process, at most
//! `max_concurrency` requests per remote endpoint. Only the main thread writes the results file,
//! one whole line per episode, flushed at once: a killed run loses only the episodes in flight, and
//! `--resume` skips every episode already written.

use super::plan::{Cell, Plan, Shard};
use super::results::{read_results, EpisodeLine};
use crate::cli::planner::{load_embedder, Loader};
use crate::cli::sim::{agent_policy, baseline_policy, DecisionTally, RunnablePolicy};
use crate::cli::{cpu_description, peak_rss_mib, rss_mib};
use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use instructnav_agent::config::AgentConfig;
use instructnav_agent::dcon::planner::SharedEmbedder;
use instructnav_models::config::BackendConfig;
use instructnav_models::pool::{BackendPool, Meter, Usage};
use instructnav_models::TextBackend;
use instructnav_sim::runner::{run_episode, HouseCache};
use instructnav_sim::{SimConfig, Suite};
use std::cell::RefCell;
use std::collections::{HashMap, HashSet};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// A model shared by the threads of this process, with what loading it cost.
struct PoolEntry {
    pool: Arc<BackendPool>,
    load_s: f64,
    rss_mib: Option<f64>,
}

/// The models of a bench process: one pool per backend file, made on first use.
#[derive(Default)]
pub struct Shared {
    jobs: usize,
    pools: Mutex<HashMap<PathBuf, PoolEntry>>,
}

impl Shared {
    /// The pool of `file`, loading its model on first use (under the lock, so two workers never
    /// load one model twice).
    fn pool(&self, file: &Path) -> Result<Arc<BackendPool>> {
        let mut pools = self.pools.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(e) = pools.get(file) {
            return Ok(Arc::clone(&e.pool));
        }
        let cfg = BackendConfig::load(file)?;
        let n = cfg.concurrency(self.jobs);
        let (t0, before) = (Instant::now(), rss_mib());
        let items = (0..n)
            .map(|_| instructnav_models::build_backend(file).map_err(anyhow::Error::from))
            .collect::<Result<Vec<Box<dyn TextBackend>>>>()?;
        let entry = PoolEntry {
            pool: BackendPool::new(items),
            load_s: t0.elapsed().as_secs_f64(),
            rss_mib: rss_mib().zip(before).map(|(a, b)| a - b),
        };
        tracing::info!(
            "{}: {} shared by the workers ({} in flight at most; loaded in {:.1} s)",
            file.display(),
            entry.pool.name(),
            n,
            entry.load_s
        );
        let pool = Arc::clone(&entry.pool);
        pools.insert(file.to_path_buf(), entry);
        Ok(pool)
    }

    /// What each loaded model cost, for the run's summary.
    fn report(&self) -> serde_json::Value {
        let pools = self.pools.lock().unwrap_or_else(|p| p.into_inner());
        let mut v: Vec<_> = pools
            .iter()
            .map(|(f, e)| {
                serde_json::json!({
                    "backend": f, "model": e.pool.name(), "in_flight_max": e.pool.size(),
                    "load_s": e.load_s, "rss_mib": e.rss_mib,
                })
            })
            .collect();
        v.sort_by_key(|x| x["backend"].to_string());
        serde_json::Value::Array(v)
    }
}

/// One worker's loader: handles into the shared pools (their meters kept, to count each
/// episode's tokens) and its own embedders.
struct WorkerLoader<'a> {
    shared: &'a Shared,
    embedders: RefCell<HashMap<PathBuf, SharedEmbedder>>,
    meters: RefCell<Vec<(PathBuf, Arc<Meter>)>>,
}

impl Loader for WorkerLoader<'_> {
    fn backend(&self, file: &Path) -> Result<Box<dyn TextBackend>> {
        let h = self.shared.pool(file)?.handle();
        self.meters
            .borrow_mut()
            .push((file.to_path_buf(), h.meter()));
        Ok(Box::new(h))
    }
    fn embedder(&self, dir: &Path) -> Result<SharedEmbedder> {
        if let Some(e) = self.embedders.borrow().get(dir) {
            return Ok(e.clone());
        }
        let e = load_embedder(dir)?;
        self.embedders
            .borrow_mut()
            .insert(dir.to_path_buf(), e.clone());
        Ok(e)
    }
}

/// `bench run`'s options.
pub struct RunOptions {
    pub out: PathBuf,
    pub jobs: usize,
    pub shard: Shard,
    pub resume: bool,
}

/// A work item: the `episode`-th episode of `cell`'s suite.
#[derive(Debug, Clone, Copy)]
struct Item {
    cell: usize,
    episode: usize,
}

/// The simulator config of a cell: the plan's file with the cell's perception mode.
fn sim_config_for(base: &SimConfig, cell: &Cell, suite: &Suite) -> SimConfig {
    let mut cfg = base.clone();
    cfg.perception.mode = suite.perception(cell.perception);
    cfg
}

/// A cell's policy, built with the worker's loader.
fn build_policy(
    cell: &Cell,
    agent: &AgentConfig,
    sim: &SimConfig,
    out: &Path,
    loader: &WorkerLoader,
) -> Result<Box<dyn RunnablePolicy>> {
    loader.meters.borrow_mut().clear();
    if let Some(p) = &cell.planner.policy {
        return baseline_policy(p, cell.seed);
    }
    let dcon = cell.planner.dcon.as_deref().unwrap_or("heuristic");
    agent_policy(
        agent,
        sim,
        dcon,
        cell.planner.backend.as_deref(),
        cell.planner.embedder.as_deref(),
        &cell.intuition.source,
        cell.intuition.backend.as_deref(),
        cell.intuition.views,
        &cell.without,
        "none",
        out,
        loader,
    )
}

/// Runs `plan` (this shard's part of it) into `opts.out`.
pub fn bench_run(
    plan: &Plan,
    agent: &AgentConfig,
    sim_base: &SimConfig,
    opts: &RunOptions,
) -> Result<()> {
    let out = &opts.out;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let results = opts.shard.results_file(out);
    let mut done: HashSet<(String, String)> = HashSet::new();
    if results.exists() && std::fs::metadata(&results).map(|m| m.len()).unwrap_or(0) > 0 {
        if !opts.resume {
            anyhow::bail!(
                "{} already has results: pass --resume to continue it, or another --out",
                results.display()
            );
        }
        let read = read_results(&results)?;
        for bad in &read.bad {
            eprintln!("{bad} (kept in the file, not counted; the episode runs again)");
        }
        done.extend(
            read.lines
                .iter()
                .map(|(_, l)| (l.cell.clone(), l.episode.clone())),
        );
    }
    for c in plan.cells.iter().filter_map(|c| c.skip.as_ref()) {
        eprintln!("{c}");
    }
    // The suites, generated once each.
    let mut suites: HashMap<(String, u64), Arc<Suite>> = HashMap::new();
    for c in &plan.cells {
        let key = (c.suite.clone(), c.seed);
        if let std::collections::hash_map::Entry::Vacant(slot) = suites.entry(key) {
            let s = Suite::generate(&c.suite, c.seed, sim_base)?;
            s.validate(sim_base)?;
            slot.insert(Arc::new(s));
        }
    }
    let suite_of = |c: &Cell| Arc::clone(&suites[&(c.suite.clone(), c.seed)]);
    let mut items = Vec::new();
    let mut k = 0usize;
    let mut skipped_done = 0usize;
    for (ci, c) in plan.cells.iter().enumerate() {
        let s = suite_of(c);
        let n = if plan.limit > 0 {
            plan.limit.min(s.episodes.len())
        } else {
            s.episodes.len()
        };
        for ei in 0..n {
            let mine = opts.shard.owns(k);
            k += 1;
            if !mine || c.skip.is_some() {
                continue;
            }
            if done.contains(&(c.id.clone(), s.episodes[ei].id.clone())) {
                skipped_done += 1;
                continue;
            }
            items.push(Item {
                cell: ci,
                episode: ei,
            });
        }
    }
    eprintln!(
        "bench {}: {} cells, {} episodes for shard {}/{} ({} already done), {} jobs",
        plan.title,
        plan.cells.len(),
        items.len() + skipped_done,
        opts.shard.index,
        opts.shard.count,
        skipped_done,
        opts.jobs
    );
    let mut file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&results)
        .with_context(|| format!("cannot write {}", results.display()))?;
    // A line cut by a kill stays a line of its own (reported as corrupt), never the start of the
    // next one.
    if std::fs::read(&results).is_ok_and(|b| b.last().is_some_and(|&c| c != b'\n')) {
        writeln!(file).with_context(|| format!("cannot write {}", results.display()))?;
    }
    let shared = Shared {
        jobs: opts.jobs,
        ..Default::default()
    };
    let bar = ProgressBar::new(items.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} episodes  {msg}  ETA {eta}")
            .expect("valid template"),
    );
    let t0 = Instant::now();
    let cursor = Mutex::new(0usize);
    let (tx, rx) = std::sync::mpsc::channel::<Result<EpisodeLine, String>>();
    let (mut written, mut failed, mut successes) = (0usize, 0usize, 0usize);
    std::thread::scope(|scope| -> Result<()> {
        for _ in 0..opts.jobs.max(1) {
            let tx = tx.clone();
            let (items, cursor, shared, suite_of) = (&items, &cursor, &shared, &suite_of);
            scope.spawn(move || {
                let loader = WorkerLoader {
                    shared,
                    embedders: RefCell::default(),
                    meters: RefCell::default(),
                };
                let mut current: Option<(usize, Box<dyn RunnablePolicy>, SimConfig)> = None;
                let mut houses = HouseCache::default();
                loop {
                    let next = {
                        let mut c = cursor.lock().unwrap_or_else(|p| p.into_inner());
                        let i = *c;
                        *c += 1;
                        items.get(i).copied()
                    };
                    let Some(item) = next else { break };
                    let cell = &plan.cells[item.cell];
                    let suite = suite_of(cell);
                    let line = run_item(
                        cell,
                        item,
                        &suite,
                        plan,
                        agent,
                        sim_base,
                        out,
                        &loader,
                        &mut current,
                        &mut houses,
                    )
                    .map_err(|e| {
                        format!("{} / {}: {e:#}", cell.id, suite.episodes[item.episode].id)
                    });
                    if tx.send(line).is_err() {
                        break;
                    }
                }
            });
        }
        drop(tx);
        for line in rx {
            match line {
                Ok(l) => {
                    let text = serde_json::to_string(&l)?;
                    file.write_all(format!("{text}\n").as_bytes())
                        .and_then(|_| file.flush())
                        .with_context(|| format!("cannot write {}", results.display()))?;
                    written += 1;
                    successes += l.success as usize;
                    bar.set_message(format!(
                        "SR so far {:.2}",
                        successes as f64 / written as f64
                    ));
                }
                Err(e) => {
                    failed += 1;
                    bar.suspend(|| eprintln!("episode failed: {e}"));
                }
            }
            bar.inc(1);
        }
        Ok(())
    })?;
    bar.finish_and_clear();
    let wall = t0.elapsed().as_secs_f64();
    let meta = serde_json::json!({
        "plan": plan.file, "table": plan.table, "shard": opts.shard, "jobs": opts.jobs,
        "episodes_run": written, "episodes_failed": failed, "episodes_already_done": skipped_done,
        "wall_s": wall,
        "episodes_per_hour": if wall > 0.0 { written as f64 * 3600.0 / wall } else { 0.0 },
        "peak_rss_mib": peak_rss_mib(), "cpu": cpu_description(), "models": shared.report(),
        "skipped_cells": plan.cells.iter().filter_map(|c| c.skip.clone()).collect::<Vec<_>>(),
    });
    let meta_file = results.with_extension("run.json");
    std::fs::write(&meta_file, serde_json::to_string_pretty(&meta)? + "\n")
        .with_context(|| format!("cannot write {}", meta_file.display()))?;
    println!(
        "{written} episodes in {wall:.0} s ({:.0} per hour, {} jobs) -> {}; {}",
        meta["episodes_per_hour"].as_f64().unwrap_or(0.0),
        opts.jobs,
        results.display(),
        meta_file.display()
    );
    if failed > 0 {
        anyhow::bail!("{failed} episodes failed to run (see above); fix and rerun with --resume");
    }
    Ok(())
}

/// Runs one item on a worker, rebuilding the policy when the cell changes.
#[allow(clippy::too_many_arguments)]
fn run_item(
    cell: &Cell,
    item: Item,
    suite: &Suite,
    plan: &Plan,
    agent: &AgentConfig,
    sim_base: &SimConfig,
    out: &Path,
    loader: &WorkerLoader,
    current: &mut Option<(usize, Box<dyn RunnablePolicy>, SimConfig)>,
    houses: &mut HouseCache,
) -> Result<EpisodeLine> {
    if current.as_ref().is_none_or(|(c, _, _)| *c != item.cell) {
        let sim = sim_config_for(sim_base, cell, suite);
        let p = build_policy(cell, agent, &sim, out, loader)?;
        *current = Some((item.cell, p, sim));
    }
    let (_, policy, sim) = current.as_mut().expect("just built");
    let ep = &suite.episodes[item.episode];
    let before: Vec<Usage> = loader
        .meters
        .borrow()
        .iter()
        .map(|(_, m)| m.usage())
        .collect();
    let t0 = Instant::now();
    let (house, scene) = houses.get(ep.house_seed, suite, sim);
    let r = run_episode(ep, house, scene, policy.as_mut(), cell.robot, sim, &mut ())?;
    let wall_s = t0.elapsed().as_secs_f64();
    let mut tally = DecisionTally::default();
    for rec in policy.take_records() {
        tally.add(&rec);
    }
    let mut usage = Usage::default();
    let mut cost = None::<f64>;
    for ((file, m), b) in loader.meters.borrow().iter().zip(&before) {
        let u = m.usage().since(b);
        usage += u;
        if let Some((_, price)) = cell.price.iter().find(|(f, _)| f == file) {
            *cost.get_or_insert(0.0) += price.cost(u.prompt_tokens, u.completion_tokens);
        }
    }
    Ok(EpisodeLine::new(
        plan,
        cell,
        policy.as_ref(),
        &r,
        tally,
        usage,
        cost,
        wall_s,
    ))
}
