//! `*-template` is bit for bit the first suites' `*-val` (the fixtures were written by the code
//! before the phrasing split, `sim episodes --suite X-val --seed 2024` at commit 001725a).

use instructnav_sim::{SimConfig, Suite};
use std::path::Path;

#[test]
fn template_suites_are_the_first_val_suites() {
    let cfg = SimConfig::default();
    for task in ["objnav", "vln", "ddn"] {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
        let old = Suite::load(&dir.join(format!("{task}-template-2024.json"))).unwrap();
        let new = Suite::generate(&format!("{task}-template"), 2024, &cfg).unwrap();
        assert_eq!(old.episodes.len(), new.episodes.len(), "{task}");
        for (a, b) in old.episodes.iter().zip(&new.episodes) {
            let mut a = a.clone();
            a.id = a.id.replace("-val-", "-template-");
            assert_eq!(&a, b, "{task}");
        }
    }
}
