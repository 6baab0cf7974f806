//! The real all-MiniLM-L6-v2 (installed from PyPI by models/fetch-weights): unit embeddings, and
//! "sofa" closer to "couch" than to "toilet".

use instructnav_models::embed::{Embedder, TextEmbedder};

#[test]
fn minilm_ranks_sofa_closer_to_couch_than_to_toilet() {
    let dir = Embedder::default_dir();
    let mut e = Embedder::load(&dir).unwrap_or_else(|err| panic!("{err}"));
    let v = e.embed(&["sofa", "a red sofa in the living room"]).unwrap();
    assert_eq!(v[0].len(), 384);
    for x in &v {
        let n: f32 = x.iter().map(|a| a * a).sum::<f32>().sqrt();
        assert!((n - 1.0).abs() < 1e-4, "unit length: {n}");
    }
    let couch = e.similarity("sofa", "couch").unwrap();
    let toilet = e.similarity("sofa", "toilet").unwrap();
    assert!(
        couch > toilet + 0.1,
        "sofa~couch {couch}, sofa~toilet {toilet}"
    );
    assert!((e.similarity("fridge", "fridge").unwrap() - 1.0).abs() < 1e-4);
    let missing = Embedder::load(std::path::Path::new("/nonexistent"))
        .err()
        .unwrap()
        .to_string();
    assert!(missing.contains("models/fetch-weights"), "{missing}");
}
