//! Which points are denoised: the LiDAR user's selection by ASPRS class and
//! return, as PDAL's `where`, LAStools' `-ignore_class` and SMRF's
//! `returns` select them. Points not selected are written byte for byte as
//! they were read and take no part in any neighbourhood (ground is not
//! pulled towards the tree points above it).
//!
//! The default, when the input carries classes (a point of class other
//! than 0 and 1): the surface classes — ground 2, building 6, water 9,
//! rail 10, road surface 11, bridge deck 17. Without classes (all 0 or 1,
//! or a format without them): every point. Withheld points are never
//! selected, and noise (7, 18) only when asked for by `--classes`.

use crate::io::PointClass;
use crate::ooc::store::Store;
use crate::{Error, Result};
use serde::Serialize;
use std::path::Path;

/// The ASPRS classes of surfaces: what is denoised by default.
pub const SURFACE_CLASSES: [u8; 6] = [2, 6, 9, 10, 11, 17];

/// The user's selection.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Selection {
    /// The classes to denoise; `None`: the default (see the module docs).
    pub classes: Option<Vec<u8>>,
    /// Classes never denoised, whatever `classes` says.
    pub ignore_classes: Vec<u8>,
    /// Last and single returns only (`return_number == number_of_returns`).
    pub last_returns: bool,
}

/// Which returns of a multi-return pulse are denoised (`--returns`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Returns {
    #[default]
    All,
    /// Last and single returns only.
    Last,
}

/// The selection made concrete for one input.
#[derive(Clone, Debug)]
pub struct Rule {
    /// Whether each class is selected.
    class: [bool; 256],
    last_returns: bool,
    /// Said in the report.
    pub description: String,
}

impl Selection {
    /// The rule for an input whose points have classes `counts` (points per
    /// class): `classified` when any point has a class other than 0 and 1.
    pub fn rule(&self, counts: &[u64; 256]) -> Rule {
        self.rule_for(is_classified(counts))
    }

    /// The rule for an input that is `classified` or not.
    pub fn rule_for(&self, classified: bool) -> Rule {
        let mut class = [false; 256];
        let description = match &self.classes {
            Some(list) => {
                for &c in list {
                    class[c as usize] = true;
                }
                let names: Vec<String> = list.iter().map(|c| c.to_string()).collect();
                format!("classes {}", names.join(","))
            }
            None if classified => {
                for c in SURFACE_CLASSES {
                    class[c as usize] = true;
                }
                "the surface classes 2,6,9,10,11,17 (the input is classified)".into()
            }
            None => {
                class = [true; 256];
                "every point (the input carries no classes)".into()
            }
        };
        for &c in &self.ignore_classes {
            class[c as usize] = false;
        }
        let mut description = description;
        if !self.ignore_classes.is_empty() {
            let names: Vec<String> = self.ignore_classes.iter().map(|c| c.to_string()).collect();
            description += &format!(", ignoring {}", names.join(","));
        }
        if self.last_returns {
            description += ", last and single returns";
        }
        Rule {
            class,
            last_returns: self.last_returns,
            description,
        }
    }
}

impl Rule {
    /// Whether the point is denoised.
    #[inline]
    pub fn selects(&self, p: &PointClass) -> bool {
        !p.withheld
            && self.class[p.class as usize]
            && (!self.last_returns || p.return_number >= p.number_of_returns)
    }
}

/// Points per class, selected and kept as they are, for the report and
/// `info`.
#[derive(Clone, Debug, Default, Serialize)]
pub struct ClassCounts {
    /// The rule, in words.
    pub rule: String,
    pub selected: u64,
    pub kept: u64,
    /// One row per class present: (class, name, points, selected).
    pub classes: Vec<ClassRow>,
}

/// One class's counts.
#[derive(Clone, Debug, Serialize)]
pub struct ClassRow {
    pub class: u8,
    pub name: &'static str,
    pub points: u64,
    pub selected: u64,
}

impl ClassCounts {
    /// Rows from points and selected points per class.
    pub fn new(rule: &Rule, points: &[u64; 256], selected: &[u64; 256]) -> ClassCounts {
        let classes: Vec<ClassRow> = (0..256)
            .filter(|&c| points[c] > 0)
            .map(|c| ClassRow {
                class: c as u8,
                name: crate::info::class_name(c as u8).unwrap_or("other"),
                points: points[c],
                selected: selected[c],
            })
            .collect();
        let selected: u64 = selected.iter().sum();
        let total: u64 = points.iter().sum();
        ClassCounts {
            rule: rule.description.clone(),
            selected,
            kept: total - selected,
            classes,
        }
    }
}

/// Whether an input whose points have classes `counts` is classified: any
/// point has a class other than 0 and 1.
pub fn is_classified(counts: &[u64; 256]) -> bool {
    counts.iter().enumerate().any(|(c, &n)| c > 1 && n > 0)
}

/// Calls its argument for consecutive chunks of the input's point classes
/// (start, classes), in point order; `false` when the input has none.
pub type ClassChunks<'a> =
    dyn Fn(&mut dyn FnMut(u64, &[PointClass]) -> Result<()>) -> Result<bool> + 'a;

/// The selection applied to one input.
pub struct Marks {
    pub counts: ClassCounts,
    /// One byte a point, 1 where selected; `None`: every point.
    pub selected: Option<Store<u8>>,
    /// Each point's class as read (0 where the input has none), when asked
    /// for.
    pub classes: Option<Store<u8>>,
}

/// Applies `sel` to an input of `n` points whose classes `chunks` reads
/// (twice: the counts decide the rule, then the rule marks the points).
/// The per-point bytes are files in `dir` (a large input's marks stay out
/// of memory), else anonymous memory; `keep_classes` keeps each point's
/// class for the output. `classified`: whether the whole scan this input is
/// part of is classified (the rule is the whole scan's); `None`: this
/// input's own classes decide.
pub fn mark(
    sel: &Selection,
    input: &Path,
    n: u64,
    chunks: &ClassChunks<'_>,
    dir: Option<&Path>,
    keep_classes: bool,
    classified: Option<bool>,
) -> Result<Marks> {
    let store = |name: &str| -> Result<Store<u8>> {
        match dir {
            Some(d) => Store::file(&d.join(name), n as usize),
            None => Store::anon(n as usize),
        }
    };
    let mut points = [0u64; 256];
    let has_classes = chunks(&mut |_, cs| {
        for c in cs {
            points[c.class as usize] += 1;
        }
        Ok(())
    })?;
    if !has_classes {
        if sel.classes.is_some() || !sel.ignore_classes.is_empty() || sel.last_returns {
            return Err(Error::Incompatible(format!(
                "{}: --classes, --ignore-classes and --returns need classes and returns                  (LAS/LAZ, or a PLY with a class property); this input has none",
                input.display()
            )));
        }
        return Ok(Marks {
            counts: ClassCounts {
                rule: "every point (the input carries no classes)".into(),
                selected: n,
                kept: 0,
                classes: Vec::new(),
            },
            selected: None,
            classes: if keep_classes {
                Some(store("classes")?)
            } else {
                None
            },
        });
    }
    let rule = sel.rule_for(classified.unwrap_or_else(|| is_classified(&points)));
    let mut selected = store("selected")?;
    let mut classes = if keep_classes {
        Some(store("classes")?)
    } else {
        None
    };
    let mut chosen = [0u64; 256];
    {
        let (m, cl) = (
            selected.as_mut_slice(),
            classes.as_mut().map(|c| c.as_mut_slice()),
        );
        let mut cl = cl;
        chunks(&mut |start, cs| {
            let s = start as usize;
            for (j, c) in cs.iter().enumerate() {
                let yes = rule.selects(c);
                m[s + j] = u8::from(yes);
                chosen[c.class as usize] += u64::from(yes);
                if let Some(cl) = cl.as_mut() {
                    cl[s + j] = c.class;
                }
            }
            Ok(())
        })?;
    }
    Ok(Marks {
        counts: ClassCounts::new(&rule, &points, &chosen),
        selected: Some(selected),
        classes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(class: u8, r: u8, n: u8, withheld: bool) -> PointClass {
        PointClass {
            class,
            return_number: r,
            number_of_returns: n,
            withheld,
        }
    }

    fn counts(classes: &[u8]) -> [u64; 256] {
        let mut c = [0u64; 256];
        for &x in classes {
            c[x as usize] += 1;
        }
        c
    }

    #[test]
    fn classified_input_selects_the_surface_classes_by_default() {
        let rule = Selection::default().rule(&counts(&[1, 2, 5, 6]));
        for c in SURFACE_CLASSES {
            assert!(rule.selects(&p(c, 1, 1, false)), "class {c}");
        }
        for c in [0, 1, 3, 4, 5, 7, 18] {
            assert!(!rule.selects(&p(c, 1, 1, false)), "class {c}");
        }
        assert!(!rule.selects(&p(2, 1, 1, true)), "withheld");
    }

    #[test]
    fn unclassified_input_selects_every_point_but_withheld_ones() {
        let rule = Selection::default().rule(&counts(&[0, 1, 1]));
        assert!(rule.selects(&p(0, 1, 1, false)) && rule.selects(&p(1, 2, 3, false)));
        assert!(!rule.selects(&p(1, 1, 1, true)));
    }

    #[test]
    fn explicit_classes_ignore_and_last_returns() {
        let sel = Selection {
            classes: Some(vec![2, 7]),
            ignore_classes: vec![7],
            last_returns: true,
        };
        let rule = sel.rule(&counts(&[2]));
        assert!(rule.selects(&p(2, 2, 2, false)));
        assert!(!rule.selects(&p(2, 1, 2, false)), "not the last return");
        assert!(!rule.selects(&p(7, 1, 1, false)), "ignored");
        assert!(!rule.selects(&p(6, 1, 1, false)), "not listed");
        assert!(rule.description.contains("ignoring 7"));
    }
}
