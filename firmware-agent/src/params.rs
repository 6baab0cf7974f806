//! The contract every part's parameters follow.
//!
//! A part (the tracker, the QP smoother, the camera model, the value maps …) declares its parameters
//! as one struct beside the code that reads them: `Deserialize` with `deny_unknown_fields`, so a
//! misspelt key is an error, and [`Params::validate`], so a value out of range is one. The struct is
//! what the part consumes; nothing copies it field by field into another. `config.rs` only reads the
//! files, places each part's table and prefixes the keys of a [`ParamError`] with the table's path
//! and the file (`agent.toml: key control.tracker.lookahead_m = -1 is out of range …`), the way
//! Nav2's parameter handlers validate per plugin under the plugin's namespace.

/// A parameter that is out of range, named by its key relative to the part's table.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("key `{key}` = {value} is out of range: {expected}")]
pub struct ParamError {
    pub key: String,
    pub value: String,
    pub expected: String,
}

impl ParamError {
    /// The same error with the key placed under `table` (`"tracker"` + `"lookahead_m"` →
    /// `"tracker.lookahead_m"`).
    pub fn under(mut self, table: &str) -> Self {
        self.key = format!("{table}.{}", self.key);
        self
    }
}

/// A part's parameters: checked after deserialisation, before the part is built.
pub trait Params {
    /// The first value out of range, with its key relative to this table.
    fn validate(&self) -> Result<(), ParamError>;
}

/// `value` must be finite and in `[lo, hi]`.
pub fn in_range(key: &str, value: f32, lo: f32, hi: f32) -> Result<(), ParamError> {
    if value.is_finite() && value >= lo && value <= hi {
        return Ok(());
    }
    Err(ParamError {
        key: key.to_string(),
        value: value.to_string(),
        expected: format!("expected a finite value in [{lo}, {hi}]"),
    })
}

/// [`in_range`] for a count.
pub fn count_in_range(key: &str, value: usize, lo: usize, hi: usize) -> Result<(), ParamError> {
    if (lo..=hi).contains(&value) {
        return Ok(());
    }
    Err(ParamError {
        key: key.to_string(),
        value: value.to_string(),
        expected: format!("expected an integer in [{lo}, {hi}]"),
    })
}

/// [`Params::validate`] of a nested table, its keys placed under `table`.
pub fn nested(table: &str, part: &dyn Params) -> Result<(), ParamError> {
    part.validate().map_err(|e| e.under(table))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_and_prefixes() {
        assert!(in_range("x", 0.5, 0.0, 1.0).is_ok());
        assert!(in_range("x", f32::NAN, 0.0, 1.0).is_err());
        let e = in_range("x", 2.0, 0.0, 1.0)
            .unwrap_err()
            .under("a")
            .under("b");
        assert_eq!(e.key, "b.a.x");
        assert_eq!(e.value, "2");
        assert!(count_in_range("n", 0, 1, 8).is_err());
        assert!(count_in_range("n", 8, 1, 8).is_ok());
    }
}
