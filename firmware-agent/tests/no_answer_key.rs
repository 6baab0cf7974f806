//! The planner has no answer key: nothing in the agent's source repeats the simulator's val
//! phrasings or val demands, and the planning and intuition code does not name the simulator crate
//! (it builds without it: `cargo clippy -p instructnav-agent --no-default-features` in `.ci/run`).

use instructnav_sim::{demands, phrasing};
use std::path::Path;

fn sources(dir: &Path, out: &mut Vec<(String, String)>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            sources(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            let text = std::fs::read_to_string(&p).unwrap().to_lowercase();
            // Backslash line continuations of string literals fold to single spaces.
            let text = text.split_whitespace().collect::<Vec<_>>().join(" ");
            out.push((p.display().to_string(), text));
        }
    }
}

/// The fixed words of a phrasing template that say something of their own: three or more words,
/// or two of 12 characters ("halt beside the {o}" → "halt beside the"; not "for me").
fn fixed_parts(template: &str) -> Vec<String> {
    template
        .to_lowercase()
        .split(['{', '}', '.', ',', '?', ';'])
        .map(|s| s.trim().to_string())
        .filter(|s| {
            let n = s.split_whitespace().count();
            n >= 3 || (n == 2 && s.len() >= 12)
        })
        .collect()
}

#[test]
fn agent_source_holds_no_val_phrasing_or_demand() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    sources(&src, &mut files);
    assert!(files.len() > 50);
    let v = &phrasing::VLN_VAL;
    let mut phrases: Vec<String> = Vec::new();
    for list in [
        phrasing::OBJNAV_VAL,
        v.exit,
        v.through,
        v.enter,
        v.pass,
        v.turn,
        v.around,
        v.stop,
    ] {
        for t in list {
            phrases.extend(fixed_parts(t));
        }
    }
    // Phrases both splits share are general English, not val's own.
    let t = &phrasing::VLN_TRAIN;
    let train: Vec<String> = [
        phrasing::OBJNAV_TRAIN,
        t.exit,
        t.through,
        t.enter,
        t.pass,
        t.turn,
        t.around,
        t.stop,
    ]
    .iter()
    .flat_map(|l| l.iter().flat_map(|x| fixed_parts(x)))
    .collect();
    phrases.retain(|p| !train.contains(p));
    for d in demands::VAL {
        phrases.push(
            d.text
                .to_lowercase()
                .trim_end_matches(['.', '?', '!'])
                .to_string(),
        );
    }
    assert!(phrases.len() > 60, "{}", phrases.len());
    for (file, text) in &files {
        for p in &phrases {
            assert!(
                !text.contains(p.as_str()),
                "{file} holds the val phrasing `{p}`"
            );
        }
    }
}

#[test]
fn planner_and_intuition_code_do_not_name_the_simulator() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    for dir in [
        "dcon",
        "intuition",
        "values",
        "map",
        "perception",
        "plan",
        "control",
        "runtime",
    ] {
        let mut files = Vec::new();
        sources(&src.join(dir), &mut files);
        for (file, text) in files {
            assert!(
                !text.contains("instructnav_sim"),
                "{file} uses the simulator crate"
            );
        }
    }
}

/// Every sentence the simulator says whole: the demands of every split and the ObjectNav requests
/// of every split (all templates with all names, drawn until none is new).
fn generated_sentences() -> Vec<String> {
    use rand::SeedableRng;
    let mut out: Vec<String> = demands::TEMPLATE
        .iter()
        .chain(demands::TRAIN)
        .chain(demands::VAL)
        .map(|d| d.text.to_string())
        .collect();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    for cat in instructnav_sim::categories::OBJNAV_GOALS {
        for split in [
            phrasing::Split::Template,
            phrasing::Split::Train,
            phrasing::Split::Val,
        ] {
            for _ in 0..400 {
                out.push(phrasing::objnav_instruction(&mut rng, cat, split));
            }
        }
    }
    out.sort();
    out.dedup();
    out.into_iter().map(|s| s.to_lowercase()).collect()
}

#[test]
fn planner_code_holds_no_sentence_the_simulator_says() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    for dir in ["dcon", "intuition", "runtime"] {
        sources(&src.join(dir), &mut files);
    }
    let sentences = generated_sentences();
    assert!(sentences.len() > 150, "{}", sentences.len());
    let mut found = Vec::new();
    for (file, text) in &files {
        for s in &sentences {
            // Also without its final stop ("Find the sofa" in a comment).
            let bare = s.trim_end_matches(['.', '?', '!']);
            if text.contains(bare) {
                found.push(format!("{file} holds the simulator's sentence `{s}`"));
            }
        }
    }
    assert!(found.is_empty(), "{}", found.join("\n"));
}
