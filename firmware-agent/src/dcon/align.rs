//! Landmark alignment: the planner's landmark → an observed label.
//!
//! In order: exact label (case, `_` / `-` and a leading article ignored, plurals folded) → synonym
//! table → embedding similarity above a threshold (when an embedder is given, e.g. MiniLM) →
//! otherwise the landmark is unobserved and the step explores. `doorway` (and door words) align to
//! the `doorway` label when one is observed.

/// Common names for the labels the detector / simulator uses.
pub const SYNONYMS: &[(&str, &str)] = &[
    ("couch", "sofa"),
    ("settee", "sofa"),
    ("tv", "tv monitor"),
    ("television", "tv monitor"),
    ("monitor", "tv monitor"),
    ("screen", "tv monitor"),
    ("tv set", "tv monitor"),
    ("potted plant", "plant"),
    ("houseplant", "plant"),
    ("flower pot", "plant"),
    ("refrigerator", "fridge"),
    ("freezer", "fridge"),
    ("tub", "bathtub"),
    ("bath", "bathtub"),
    ("wc", "toilet"),
    ("loo", "toilet"),
    ("door", "doorway"),
    ("entrance", "doorway"),
    ("exit", "doorway"),
    ("door frame", "doorway"),
    ("table", "dining table"),
    ("kitchen table", "dining table"),
    ("computer", "laptop"),
    ("notebook", "laptop"),
    ("shelf", "bookshelf"),
    ("bookcase", "bookshelf"),
    ("closet", "wardrobe"),
    ("bin", "trash can"),
    ("garbage can", "trash can"),
    ("stove", "oven"),
    ("cooker", "oven"),
    ("washer", "washing machine"),
    ("kitchen counter", "counter"),
    ("worktop", "counter"),
    ("mug", "cup"),
    ("night stand", "nightstand"),
    ("bedside table", "nightstand"),
    ("fruit", "fruit bowl"),
];

/// Similarity of two labels in [-1, 1] (e.g. cosine of sentence embeddings).
pub type Similarity<'a> = &'a dyn Fn(&str, &str) -> f32;

/// Lowercase, `_` / `-` as spaces, no leading article, single spaces.
pub fn normalise(s: &str) -> String {
    let s = s.trim().to_lowercase().replace(['_', '-'], " ");
    let s = s
        .trim_start_matches("the ")
        .trim_start_matches("a ")
        .trim_start_matches("an ");
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

fn singular(s: &str) -> &str {
    s.strip_suffix('s').filter(|t| t.len() > 2).unwrap_or(s)
}

/// The observed label `landmark` refers to, if any. `similarity(a, b)` in [-1, 1] is optional.
pub fn align<'a>(
    landmark: &str,
    observed: &'a [String],
    similarity: Option<Similarity>,
    threshold: f32,
) -> Option<&'a str> {
    let want = normalise(landmark);
    if want.is_empty() {
        return None;
    }
    let norm: Vec<String> = observed.iter().map(|o| normalise(o)).collect();
    let find = |w: &str| {
        norm.iter()
            .position(|o| o == w || singular(o) == singular(w))
    };
    if let Some(i) = find(&want) {
        return Some(&observed[i]);
    }
    for (syn, label) in SYNONYMS {
        if singular(&want) == *syn || want == *syn {
            if let Some(i) = find(label) {
                return Some(&observed[i]);
            }
        }
    }
    let sim = similarity?;
    let (best, score) = observed
        .iter()
        .map(|o| (o, sim(&want, &normalise(o))))
        .max_by(|a, b| a.1.total_cmp(&b.1))?;
    (score >= threshold).then_some(best.as_str())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_synonym_then_unobserved() {
        let observed: Vec<String> = ["tv_monitor", "sofa", "doorway", "dining_table"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        assert_eq!(align("The Sofa", &observed, None, 0.5), Some("sofa"));
        assert_eq!(align("sofas", &observed, None, 0.5), Some("sofa"));
        assert_eq!(align("couch", &observed, None, 0.5), Some("sofa"));
        assert_eq!(
            align("television", &observed, None, 0.5),
            Some("tv_monitor")
        );
        assert_eq!(align("door", &observed, None, 0.5), Some("doorway"));
        assert_eq!(align("table", &observed, None, 0.5), Some("dining_table"));
        assert_eq!(align("fridge", &observed, None, 0.5), None);
        assert_eq!(align("", &observed, None, 0.5), None);
        // An embedder decides what the tables do not know, above its threshold only.
        let sim = |a: &str, b: &str| {
            if a == "lounge chair" && b == "sofa" {
                0.8
            } else {
                0.1
            }
        };
        assert_eq!(
            align("lounge chair", &observed, Some(&sim), 0.6),
            Some("sofa")
        );
        assert_eq!(align("lounge chair", &observed, Some(&sim), 0.9), None);
    }
}
