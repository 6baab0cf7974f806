//! Writes every fuzz target's seed corpus: `fuzz-seeds DIR [TARGET...]` fills `DIR/TARGET/`;
//! `fuzz-seeds --list` prints the targets and what they read.

use anyhow::Context;

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1).peekable();
    if args.peek().map(String::as_str) == Some("--list") {
        for t in instructnav_fuzz::TARGETS {
            println!("{} {}", t.name, t.what);
        }
        return Ok(());
    }
    let dir = std::path::PathBuf::from(args.next().context("usage: fuzz-seeds DIR [TARGET...]")?);
    let mut names: Vec<String> = args.collect();
    if names.is_empty() {
        names = instructnav_fuzz::TARGETS
            .iter()
            .map(|t| t.name.to_string())
            .collect();
    }
    for name in names {
        instructnav_fuzz::target(&name).with_context(|| format!("no fuzz target {name:?}"))?;
        let n = instructnav_fuzz::seeds::write(&name, &dir.join(&name))
            .with_context(|| format!("seeds of {name}"))?;
        println!("{name}: {n} seeds in {}", dir.join(&name).display());
    }
    Ok(())
}
