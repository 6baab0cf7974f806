//! `instructnav bench report DIR… --out REPORT/`: merges the results files of one or more runs
//! (shards, machines) and writes the tables in the paper's layouts, with intervals and paired tests.
//!
//! Outputs: `report.md` (the layout's tables, then one detail table per suite, then the plots),
//! `table.csv` (the layout's numbers), `details.csv` (every statistic of every row), the PNG plots
//! ([`super::plots`]) and `index.html`, all of it in one self-contained page ([`super::html`]).
//! Rows are compared with the first row of their suite (the plan's first planner) on the episodes
//! both ran.

use super::results::{read_results, EpisodeLine};
use super::stats::{bootstrap_mean, mcnemar_exact, mean, quantile, wilson, Z95};
use anyhow::{Context, Result};
use instructnav_sim::EpisodeKind;
use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Resamples of the SPL bootstrap.
const RESAMPLES: usize = 2000;

/// Every line of every `results*.jsonl` in `dirs`, each episode once.
pub fn merge(dirs: &[PathBuf]) -> Result<Vec<EpisodeLine>> {
    let mut files = Vec::new();
    for d in dirs {
        let mut here: Vec<PathBuf> = std::fs::read_dir(d)
            .with_context(|| format!("cannot read bench output {}", d.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("results") && n.ends_with(".jsonl"))
            })
            .collect();
        if here.is_empty() {
            anyhow::bail!(
                "{}: no results*.jsonl (not a `bench run` output?)",
                d.display()
            );
        }
        here.sort();
        files.extend(here);
    }
    let mut seen: HashMap<(String, String), (PathBuf, usize)> = HashMap::new();
    let mut lines = Vec::new();
    let mut clashes = Vec::new();
    for f in &files {
        let r = read_results(f)?;
        for b in &r.bad {
            eprintln!("{b} (skipped; the other lines are kept)");
        }
        for (at, l) in r.lines {
            let key = (l.cell.clone(), l.episode.clone());
            if let Some((f0, at0)) = seen.get(&key) {
                clashes.push(format!(
                    "episode {} of cell {} is in {} line {at0} and in {} line {at}",
                    key.1,
                    key.0,
                    f0.display(),
                    f.display()
                ));
                continue;
            }
            seen.insert(key, (f.clone(), at));
            lines.push(l);
        }
    }
    if !clashes.is_empty() {
        anyhow::bail!(
            "{} episodes were written by two shards or runs (overlapping --shard or a copied file):\n  {}",
            clashes.len(),
            clashes.join("\n  ")
        );
    }
    Ok(lines)
}

/// The statistics of one row on one suite.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RowStats {
    pub table: String,
    pub suite: String,
    pub task: EpisodeKind,
    pub row: String,
    pub privileged: bool,
    pub episodes: usize,
    pub sr: f64,
    pub sr_lo: f64,
    pub sr_hi: f64,
    pub spl: f64,
    pub spl_lo: f64,
    pub spl_hi: f64,
    pub ne: f64,
    pub tl: f64,
    pub osr: f64,
    /// Against the suite's first row, on the episodes both ran.
    pub paired_with: Option<String>,
    pub paired_episodes: usize,
    pub d_sr: Option<f64>,
    pub mcnemar_p: Option<f64>,
    pub d_spl: Option<f64>,
    pub d_spl_lo: Option<f64>,
    pub d_spl_hi: Option<f64>,
    pub latency_p50_ms: Option<f64>,
    pub latency_p95_ms: Option<f64>,
    pub decisions_per_episode: f64,
    pub tokens_in_per_episode: f64,
    pub tokens_out_per_episode: f64,
    pub cost_per_episode_usd: Option<f64>,
    pub fallback_rate: f64,
    pub parse_failure_rate: f64,
    /// Every decision's latency (for the histograms; not a column).
    #[serde(skip)]
    pub latency_ms: Vec<f64>,
}

#[cfg(test)]
impl RowStats {
    /// A row with no episodes, for tests of what is drawn from it.
    pub fn empty(table: &str, suite: &str, row: &str) -> Self {
        let mut s = stats_of(&(table, suite, row), &[], None);
        s.task = EpisodeKind::Objnav;
        s
    }
}

/// The distinct keys of `items`, in order of first appearance.
pub(super) fn in_order<T, K: PartialEq>(
    items: impl IntoIterator<Item = T>,
    key: impl Fn(&T) -> K,
) -> Vec<K> {
    let mut out = Vec::new();
    for x in items {
        let k = key(&x);
        if !out.contains(&k) {
            out.push(k);
        }
    }
    out
}

/// One row per (table, suite, row label) in order of first appearance, a suite's rows together;
/// each compared with its suite's first row.
pub fn row_stats(lines: &[EpisodeLine]) -> Vec<RowStats> {
    let mut groups: HashMap<(&str, &str, &str), Vec<&EpisodeLine>> = HashMap::new();
    for l in lines {
        groups
            .entry((&l.table, &l.suite, &l.row))
            .or_default()
            .push(l);
    }
    let rows = in_order(lines, |l| {
        (l.table.as_str(), l.suite.as_str(), l.row.as_str())
    });
    let mut out = Vec::new();
    for (t, s) in in_order(&rows, |&&(t, s, _)| (t, s)) {
        let suite_rows: Vec<_> = rows.iter().filter(|(a, b, _)| (*a, *b) == (t, s)).collect();
        let reference = &groups[suite_rows[0]];
        for (i, key) in suite_rows.into_iter().enumerate() {
            out.push(stats_of(key, &groups[key], (i > 0).then_some(reference)));
        }
    }
    out
}

fn stats_of(
    &(table, suite, row): &(&str, &str, &str),
    g: &[&EpisodeLine],
    reference: Option<&Vec<&EpisodeLine>>,
) -> RowStats {
    let n = g.len();
    let k = g.iter().filter(|l| l.success).count();
    let (sr_lo, sr_hi) = wilson(k, n, Z95);
    let spl: Vec<f64> = g.iter().map(|l| l.spl as f64).collect();
    let (spl_lo, spl_hi) = bootstrap_mean(&spl, RESAMPLES);
    let f = |x: fn(&EpisodeLine) -> f64| mean(&g.iter().map(|l| x(l)).collect::<Vec<_>>());
    let latencies: Vec<f64> = g
        .iter()
        .flat_map(|l| l.latency_ms.iter().copied())
        .collect();
    let decisions: usize = g.iter().map(|l| l.decisions).sum();
    let rate = |x: usize| {
        if decisions == 0 {
            0.0
        } else {
            x as f64 / decisions as f64
        }
    };
    let costs: Vec<f64> = g.iter().filter_map(|l| l.cost_usd).collect();
    let mut s = RowStats {
        table: table.to_string(),
        suite: suite.to_string(),
        task: g.first().map_or(EpisodeKind::Objnav, |l| l.task),
        row: row.to_string(),
        privileged: g.iter().any(|l| l.privileged),
        episodes: n,
        sr: k as f64 / n.max(1) as f64,
        sr_lo,
        sr_hi,
        spl: mean(&spl),
        spl_lo,
        spl_hi,
        ne: f(|l| l.ne as f64),
        tl: f(|l| l.tl as f64),
        osr: f(|l| l.osr as u8 as f64),
        paired_with: None,
        paired_episodes: 0,
        d_sr: None,
        mcnemar_p: None,
        d_spl: None,
        d_spl_lo: None,
        d_spl_hi: None,
        latency_p50_ms: quantile(&latencies, 0.5),
        latency_p95_ms: quantile(&latencies, 0.95),
        decisions_per_episode: decisions as f64 / n.max(1) as f64,
        tokens_in_per_episode: f(|l| l.prompt_tokens as f64),
        tokens_out_per_episode: f(|l| l.completion_tokens as f64),
        cost_per_episode_usd: (!costs.is_empty()).then(|| mean(&costs)),
        fallback_rate: rate(g.iter().map(|l| l.fallbacks).sum()),
        parse_failure_rate: rate(g.iter().map(|l| l.parse_failures).sum()),
        latency_ms: latencies,
    };
    if let Some(r) = reference {
        let by_ep: HashMap<&str, &EpisodeLine> =
            r.iter().map(|l| (l.episode.as_str(), *l)).collect();
        let pairs: Vec<(&EpisodeLine, &EpisodeLine)> = g
            .iter()
            .filter_map(|l| by_ep.get(l.episode.as_str()).map(|a| (*a, *l)))
            .collect();
        if !pairs.is_empty() {
            let b = pairs
                .iter()
                .filter(|(a, x)| a.success && !x.success)
                .count();
            let c = pairs
                .iter()
                .filter(|(a, x)| !a.success && x.success)
                .count();
            let dspl: Vec<f64> = pairs.iter().map(|(a, x)| (x.spl - a.spl) as f64).collect();
            let (lo, hi) = bootstrap_mean(&dspl, RESAMPLES);
            s.paired_with = Some(r[0].row.clone());
            s.paired_episodes = pairs.len();
            s.d_sr = Some((c as f64 - b as f64) / pairs.len() as f64);
            s.mcnemar_p = Some(mcnemar_exact(b, c));
            s.d_spl = Some(mean(&dspl));
            s.d_spl_lo = Some(lo);
            s.d_spl_hi = Some(hi);
        }
    }
    s
}

/// The paper's Table 1 columns for a task.
fn table1_columns(task: EpisodeKind) -> &'static [&'static str] {
    match task {
        EpisodeKind::Objnav => &["NE", "SR", "SPL"],
        EpisodeKind::Vln => &["TL", "NE", "OSR", "SR", "SPL"],
        EpisodeKind::Ddn => &["TL", "SR", "SPL"],
    }
}

fn metric(s: &RowStats, m: &str) -> String {
    match m {
        "NE" => format!("{:.2}", s.ne),
        "TL" => format!("{:.2}", s.tl),
        "OSR" => format!("{:.3}", s.osr),
        "SR" => format!("{:.3} [{:.3}, {:.3}]", s.sr, s.sr_lo, s.sr_hi),
        "SPL" => format!("{:.3} [{:.3}, {:.3}]", s.spl, s.spl_lo, s.spl_hi),
        _ => String::new(),
    }
}

/// The row as the tables and plots show it: privileged rows say so.
pub(super) fn label(s: &RowStats) -> String {
    if s.privileged {
        format!("{} (privileged)", s.row)
    } else {
        s.row.clone()
    }
}

/// `x` to `digits` decimals, or a dash.
pub(super) fn opt(x: Option<f64>, digits: usize) -> String {
    x.map(|v| format!("{v:.digits$}"))
        .unwrap_or_else(|| "–".into())
}

/// The report's Markdown and its layout table as CSV.
pub fn render(stats: &[RowStats]) -> (String, String) {
    let mut md = String::new();
    let mut csv = String::from("table,suite,row,metric,value,lo,hi\n");
    for t in in_order(stats, |s| s.table.as_str()) {
        let rows: Vec<&RowStats> = stats.iter().filter(|s| s.table == t).collect();
        let suites = in_order(&rows, |s| (s.suite.as_str(), s.task));
        let _ = writeln!(md, "## {t}\n");
        let _ = writeln!(
            md,
            "SR with Wilson 95 % intervals, SPL with bootstrap 95 % intervals ({RESAMPLES} resamples); privileged rows read the simulator's state and are upper bounds, not results.\n"
        );
        if t == "table1" {
            for (suite, task) in &suites {
                let cols = table1_columns(*task);
                let _ = writeln!(
                    md,
                    "### {suite}\n\n| | {} |\n|---|{}",
                    cols.join(" | "),
                    "---|".repeat(cols.len())
                );
                for s in rows.iter().filter(|s| s.suite == *suite) {
                    let _ = writeln!(
                        md,
                        "| {} | {} |",
                        label(s),
                        cols.iter()
                            .map(|c| metric(s, c))
                            .collect::<Vec<_>>()
                            .join(" | ")
                    );
                }
                md.push('\n');
            }
        } else {
            // Table 4 / 5: one row per configuration, SR / SPL per suite.
            let labels = in_order(&rows, |s| label(s));
            let head: Vec<String> = suites
                .iter()
                .flat_map(|(s, _)| [format!("{s} SR"), format!("{s} SPL")])
                .collect();
            let _ = writeln!(
                md,
                "| | {} |\n|---|{}",
                head.join(" | "),
                "---|".repeat(head.len())
            );
            for l in &labels {
                let cells: Vec<String> = suites
                    .iter()
                    .flat_map(|(suite, _)| {
                        match rows.iter().find(|s| s.suite == *suite && &label(s) == l) {
                            Some(s) => [metric(s, "SR"), metric(s, "SPL")],
                            None => ["–".into(), "–".into()],
                        }
                    })
                    .collect();
                let _ = writeln!(md, "| {l} | {} |", cells.join(" | "));
            }
            md.push('\n');
        }
        for s in &rows {
            for (m, v, lo, hi) in [
                ("SR", s.sr, Some(s.sr_lo), Some(s.sr_hi)),
                ("SPL", s.spl, Some(s.spl_lo), Some(s.spl_hi)),
                ("NE", s.ne, None, None),
                ("TL", s.tl, None, None),
                ("OSR", s.osr, None, None),
            ] {
                let _ = writeln!(
                    csv,
                    "{t},{},{},{m},{v:.4},{},{}",
                    s.suite,
                    csv_field(&label(s)),
                    opt(lo, 4),
                    opt(hi, 4)
                );
            }
        }
        let _ = writeln!(md, "### Details\n\nΔ against the suite's first row on the same episodes (McNemar's exact p for SR, paired bootstrap for SPL); latency over all decisions.\n");
        let _ = writeln!(md, "| suite | row | n | ΔSR (p) | ΔSPL [95 %] | latency p50 / p95 ms | decisions / ep | tokens in / out per ep | cost / ep | fallbacks | parse failures |\n|---|---|---|---|---|---|---|---|---|---|---|");
        for s in &rows {
            let dsr = match (s.d_sr, s.mcnemar_p) {
                (Some(d), Some(p)) if p < 0.001 => format!("{d:+.3} (p < 0.001)"),
                (Some(d), Some(p)) => format!("{d:+.3} (p {p:.3})"),
                _ => "reference".into(),
            };
            let dspl = match (s.d_spl, s.d_spl_lo, s.d_spl_hi) {
                (Some(d), Some(lo), Some(hi)) => format!("{d:+.3} [{lo:+.3}, {hi:+.3}]"),
                _ => "reference".into(),
            };
            let _ = writeln!(
                md,
                "| {} | {} | {} | {dsr} | {dspl} | {} / {} | {:.1} | {:.0} / {:.0} | {} | {:.1} % | {:.1} % |",
                s.suite,
                label(s),
                s.episodes,
                opt(s.latency_p50_ms, 1),
                opt(s.latency_p95_ms, 1),
                s.decisions_per_episode,
                s.tokens_in_per_episode,
                s.tokens_out_per_episode,
                s.cost_per_episode_usd.map(|c| format!("${c:.4}")).unwrap_or_else(|| "–".into()),
                100.0 * s.fallback_rate,
                100.0 * s.parse_failure_rate
            );
        }
        md.push('\n');
    }
    (md, csv)
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// Every statistic of every row as CSV.
pub fn details_csv(stats: &[RowStats]) -> String {
    let mut out = String::new();
    let head = serde_json::to_value(&stats[0]).expect("serialises");
    let keys: Vec<String> = head.as_object().expect("object").keys().cloned().collect();
    let _ = writeln!(out, "{}", keys.join(","));
    for s in stats {
        let v = serde_json::to_value(s).expect("serialises");
        let row: Vec<String> = keys
            .iter()
            .map(|k| match &v[k] {
                serde_json::Value::Null => String::new(),
                serde_json::Value::String(x) => csv_field(x),
                x => x.to_string(),
            })
            .collect();
        let _ = writeln!(out, "{}", row.join(","));
    }
    out
}

/// `bench report`: merges `dirs` and writes `report.md`, `table.csv`, `details.csv`, the plots and
/// `index.html` into `out`.
pub fn bench_report(dirs: &[PathBuf], out: &Path) -> Result<()> {
    let lines = merge(dirs)?;
    if lines.is_empty() {
        anyhow::bail!("no episode results in {:?}", dirs);
    }
    let stats = row_stats(&lines);
    let (md, csv) = render(&stats);
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut runs = String::new();
    for d in dirs {
        for e in std::fs::read_dir(d).into_iter().flatten().flatten() {
            let p = e.path();
            if !p.to_string_lossy().ends_with(".run.json") {
                continue;
            }
            let text = std::fs::read_to_string(&p).unwrap_or_default();
            let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) else {
                eprintln!("{}: not a run summary (skipped)", p.display());
                continue;
            };
            let _ = writeln!(
                runs,
                "- {}: {} episodes in {:.0} s ({:.0} per hour, {} jobs), peak RSS {} MiB, {}",
                p.display(),
                v["episodes_run"],
                v["wall_s"].as_f64().unwrap_or(0.0),
                v["episodes_per_hour"].as_f64().unwrap_or(0.0),
                v["jobs"],
                opt(v["peak_rss_mib"].as_f64(), 0),
                v["cpu"].as_str().unwrap_or("?")
            );
        }
    }
    let mut text = format!(
        "# Bench report\n\n{} episodes from {}.\n\n{runs}\n{md}",
        lines.len(),
        dirs.iter()
            .map(|d| d.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    let pictures = match super::plots::draw_all(&stats, out) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("bench report: no plots: {e:#}");
            let _ = writeln!(text, "## Plots\n\nNot drawn: {e:#}.");
            Vec::new()
        }
    };
    if !pictures.is_empty() {
        let _ = writeln!(text, "## Plots\n");
        for p in &pictures {
            let _ = writeln!(text, "![{}]({})\n\n*{}*\n", p.caption, p.file, p.caption);
        }
    }
    let page = super::html::page("instructnav bench report", &text, out)?;
    for (name, body) in [
        ("report.md", text),
        ("table.csv", csv),
        ("details.csv", details_csv(&stats)),
        ("index.html", page),
    ] {
        let f = out.join(name);
        std::fs::write(&f, body).with_context(|| format!("cannot write {}", f.display()))?;
    }
    println!(
        "{} episodes, {} rows -> {}/report.md, table.csv, details.csv, index.html, {} plots",
        lines.len(),
        stats.len(),
        out.display(),
        pictures.len()
    );
    Ok(())
}
