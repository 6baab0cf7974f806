//! Detector class ids to the labels the agent keeps on its map (`[ros.labels]` in the robot file).
//!
//! A `vision_msgs` hypothesis names its class by a string `class_id`. Detectors that number their
//! classes (YOLO, MobileNet-SSD, depthai-ros: `"56"`) are read through a class table: the
//! detector's own `vision_msgs/LabelInfo` when one has arrived (its `threshold` honoured), else the
//! table named by `classes` (`"coco"`, `"voc"`, or a file). A `class_id` that is not a number is
//! a name already. Either way the name is lower-cased and trimmed, then `rename` maps it to the
//! agent's word for it (`couch` → `sofa`): the table file's renames first, the robot file's over
//! them. Numbered ids that no table holds, and `ignore`d classes, are dropped and counted.
//!
//! Table files are TOML (`classes = [...]`, optional `ignore = [...]` and `[rename]`, as
//! `config/labels/coco.toml`) or plain text with one class name per line (the `coco.names` /
//! `labels.txt` files detectors ship), class id = line number from 0.

use serde::Deserialize;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

/// The shipped tables, compiled in (`classes = "coco"` / `"voc"`).
pub const COCO_TOML: &str = include_str!("../../../../config/labels/coco.toml");
pub const VOC_TOML: &str = include_str!("../../../../config/labels/voc.toml");

/// `[ros.labels]`.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct LabelsConfig {
    /// `"coco"`, `"voc"`, a table file (relative to the robot file), or `""`: no table (numbered
    /// ids only through a LabelInfo).
    pub classes: String,
    /// Detector class name → agent label; over the table file's own `rename`.
    pub rename: BTreeMap<String, String>,
    /// Detections scoring below this are dropped (a LabelInfo's `threshold` can raise it).
    pub min_score: f32,
    /// The table `classes` names, loaded with the config ([`ClassTable::load`]).
    #[serde(skip)]
    pub table: ClassTable,
}

impl Default for LabelsConfig {
    fn default() -> Self {
        let mut c = LabelsConfig {
            classes: "coco".into(),
            rename: BTreeMap::new(),
            min_score: 0.0,
            table: ClassTable::default(),
        };
        c.table = ClassTable::parse_toml(COCO_TOML, Path::new("<embedded>/coco.toml"))
            .expect("the shipped COCO table parses (unit test)");
        c
    }
}

impl crate::params::Params for LabelsConfig {
    fn validate(&self) -> Result<(), crate::params::ParamError> {
        crate::params::in_range("min_score", self.min_score, 0.0, 1.0)
    }
}

/// A class table could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ClassTableError {
    #[error("cannot read class table {file}: {reason}")]
    Io {
        file: PathBuf,
        reason: std::io::Error,
    },
    #[error("class table {file}: {message}")]
    Parse { file: PathBuf, message: String },
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct TableFile {
    classes: Vec<String>,
    #[serde(default)]
    ignore: Vec<String>,
    #[serde(default)]
    rename: BTreeMap<String, String>,
}

/// Most classes a table or LabelInfo may hold (`uint16` ids; real detectors have ≤ a few thousand).
pub const MAX_CLASSES: usize = 65_536;
/// Longest class name kept (bytes); longer names are cut at a character boundary.
pub const MAX_NAME_BYTES: usize = 64;

/// Class ids → names, names → agent labels.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ClassTable {
    /// Class id k → name (lower case), as the table file lists them.
    names: Vec<String>,
    ignore: Vec<String>,
    rename: HashMap<String, String>,
}

/// What a hypothesis's `class_id` turned into.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Resolved<'a> {
    Label(&'a str),
    /// A number no table holds.
    UnknownId,
    /// A class the table ignores (a network's background) or an empty name.
    Ignored,
}

/// `name` lower-cased, trimmed and cut to [`MAX_NAME_BYTES`].
pub fn normalise(name: &str) -> String {
    let mut s = name.trim().to_lowercase();
    if s.len() > MAX_NAME_BYTES {
        let mut end = MAX_NAME_BYTES;
        while !s.is_char_boundary(end) {
            end -= 1;
        }
        s.truncate(end);
    }
    s
}

impl ClassTable {
    /// The table `cfg.classes` names (relative to `robot_file`), with `cfg.rename` over its own.
    pub fn load(cfg: &LabelsConfig, robot_file: &Path) -> Result<Self, ClassTableError> {
        let mut t = match cfg.classes.trim() {
            "" => ClassTable::default(),
            "coco" => Self::parse_toml(COCO_TOML, Path::new("<embedded>/coco.toml"))?,
            "voc" => Self::parse_toml(VOC_TOML, Path::new("<embedded>/voc.toml"))?,
            path => {
                let file = robot_file.parent().unwrap_or(Path::new(".")).join(path);
                let text =
                    std::fs::read_to_string(&file).map_err(|reason| ClassTableError::Io {
                        file: file.clone(),
                        reason,
                    })?;
                if file.extension().is_some_and(|e| e == "toml") {
                    Self::parse_toml(&text, &file)?
                } else {
                    Self::parse_lines(&text, &file)?
                }
            }
        };
        for (from, to) in &cfg.rename {
            t.rename.insert(normalise(from), normalise(to));
        }
        Ok(t)
    }

    pub fn parse_toml(text: &str, file: &Path) -> Result<Self, ClassTableError> {
        let f: TableFile = toml::from_str(text).map_err(|e| ClassTableError::Parse {
            file: file.to_path_buf(),
            message: e.to_string(),
        })?;
        let mut t = Self::from_names(f.classes, file)?;
        t.ignore = f.ignore.iter().map(|s| normalise(s)).collect();
        t.rename = f
            .rename
            .iter()
            .map(|(a, b)| (normalise(a), normalise(b)))
            .collect();
        Ok(t)
    }

    /// One class name per line; blank lines count (an id with no name, dropped), `#` lines do not.
    pub fn parse_lines(text: &str, file: &Path) -> Result<Self, ClassTableError> {
        let names = text
            .lines()
            .filter(|l| !l.trim_start().starts_with('#'))
            .map(str::to_string)
            .collect();
        Self::from_names(names, file)
    }

    fn from_names(names: Vec<String>, file: &Path) -> Result<Self, ClassTableError> {
        if names.len() > MAX_CLASSES {
            return Err(ClassTableError::Parse {
                file: file.to_path_buf(),
                message: format!("{} classes, at most {MAX_CLASSES}", names.len()),
            });
        }
        Ok(ClassTable {
            names: names.iter().map(|n| normalise(n)).collect(),
            ignore: Vec::new(),
            rename: HashMap::new(),
        })
    }

    pub fn len(&self) -> usize {
        self.names.len()
    }

    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    /// The agent label of class `name` (already normalised).
    fn label_of<'a>(&'a self, name: &'a str) -> Resolved<'a> {
        if name.is_empty() || self.ignore.iter().any(|i| i == name) {
            return Resolved::Ignored;
        }
        Resolved::Label(self.rename.get(name).map_or(name, String::as_str))
    }

    /// The agent label of a hypothesis's `class_id`, through `info` (a LabelInfo's id → name)
    /// when given, else this table. `scratch` holds a normalised name that is not in a table.
    pub fn resolve<'a>(
        &'a self,
        class_id: &str,
        info: Option<&'a HashMap<u16, String>>,
        scratch: &'a mut String,
    ) -> Resolved<'a> {
        let id = class_id.trim();
        if !id.is_empty() && id.bytes().all(|b| b.is_ascii_digit()) {
            // A number too large for any table is an unknown id, not a name.
            let k = id.parse::<usize>().unwrap_or(usize::MAX);
            let name = match info {
                Some(m) => u16::try_from(k).ok().and_then(|k| m.get(&k)),
                None => self.names.get(k),
            };
            return match name {
                Some(n) => self.label_of(n),
                None => Resolved::UnknownId,
            };
        }
        *scratch = normalise(id);
        self.label_of(scratch)
    }

    /// The class id a detector using this table would give an object the agent calls `label`
    /// (the lowest id whose name, or its rename, is `label`); `None` when no class of the table
    /// is that. The simulator's recorder uses it to write detections as a COCO detector would.
    pub fn id_of(&self, label: &str) -> Option<usize> {
        let label = normalise(label);
        self.names
            .iter()
            .position(|n| matches!(self.label_of(n), Resolved::Label(l) if l == label))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn coco() -> ClassTable {
        ClassTable::load(&LabelsConfig::default(), Path::new("robot.toml")).unwrap()
    }

    #[test]
    fn shipped_tables_have_their_sizes_and_household_names() {
        let t = coco();
        assert_eq!(t.len(), 80);
        let mut s = String::new();
        assert_eq!(t.resolve("56", None, &mut s), Resolved::Label("chair"));
        assert_eq!(t.resolve("57", None, &mut s), Resolved::Label("sofa"));
        assert_eq!(t.resolve("62", None, &mut s), Resolved::Label("tv_monitor"));
        assert_eq!(t.resolve(" 72 ", None, &mut s), Resolved::Label("fridge"));
        assert_eq!(t.resolve("80", None, &mut s), Resolved::UnknownId);
        assert_eq!(t.resolve("99999999999", None, &mut s), Resolved::UnknownId);
        // Names pass through the renames too (a detector that publishes names).
        assert_eq!(t.resolve("Couch", None, &mut s), Resolved::Label("sofa"));
        assert_eq!(
            t.resolve("wardrobe", None, &mut s),
            Resolved::Label("wardrobe")
        );
        assert_eq!(t.resolve("  ", None, &mut s), Resolved::Ignored);
        assert_eq!(t.id_of("sofa"), Some(57));
        assert_eq!(t.id_of("plant"), Some(58));
        assert_eq!(t.id_of("wardrobe"), None);
        let voc = ClassTable::load(
            &LabelsConfig {
                classes: "voc".into(),
                ..Default::default()
            },
            Path::new("r.toml"),
        )
        .unwrap();
        assert_eq!(voc.len(), 21);
        assert_eq!(voc.resolve("0", None, &mut s), Resolved::Ignored);
        assert_eq!(voc.resolve("18", None, &mut s), Resolved::Label("sofa"));
    }

    #[test]
    fn label_info_replaces_the_table_and_robot_renames_win() {
        let mut cfg = LabelsConfig::default();
        cfg.rename.insert("Chair".into(), "seat".into());
        let t = ClassTable::load(&cfg, Path::new("robot.toml")).unwrap();
        let mut s = String::new();
        assert_eq!(t.resolve("56", None, &mut s), Resolved::Label("seat"));
        let info: HashMap<u16, String> = [(3, "couch".to_string())].into();
        assert_eq!(t.resolve("3", Some(&info), &mut s), Resolved::Label("sofa"));
        assert_eq!(t.resolve("56", Some(&info), &mut s), Resolved::UnknownId);
        assert_eq!(t.resolve("70000", Some(&info), &mut s), Resolved::UnknownId);
    }

    #[test]
    fn table_files_in_both_formats_and_errors_name_the_file() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(
            dir.path().join("labels.txt"),
            "background\n# comment\nmug\n\nkettle\n",
        )
        .unwrap();
        std::fs::write(
            dir.path().join("mine.toml"),
            "classes = [\"a\", \"b\"]\n[rename]\nb = \"bee\"\n",
        )
        .unwrap();
        std::fs::write(dir.path().join("bad.toml"), "classes = 3\n").unwrap();
        let robot = dir.path().join("robot.toml");
        let load = |classes: &str| {
            ClassTable::load(
                &LabelsConfig {
                    classes: classes.into(),
                    ..Default::default()
                },
                &robot,
            )
        };
        let t = load("labels.txt").unwrap();
        let mut s = String::new();
        assert_eq!(t.len(), 4);
        assert_eq!(t.resolve("1", None, &mut s), Resolved::Label("mug"));
        assert_eq!(t.resolve("2", None, &mut s), Resolved::Ignored);
        assert_eq!(t.resolve("3", None, &mut s), Resolved::Label("kettle"));
        let t = load("mine.toml").unwrap();
        assert_eq!(t.resolve("1", None, &mut s), Resolved::Label("bee"));
        let e = load("bad.toml").unwrap_err().to_string();
        assert!(e.contains("bad.toml"), "{e}");
        let e = load("missing.txt").unwrap_err().to_string();
        assert!(e.contains("missing.txt"), "{e}");
        // Over-long names are cut at a character boundary.
        let long = "é".repeat(100);
        assert!(normalise(&long).len() <= MAX_NAME_BYTES);
    }
}
