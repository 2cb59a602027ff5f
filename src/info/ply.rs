//! PLY: the elements and their properties with their declared types, and
//! the class counts when the vertices have a class property.
//!
//! The header is read as text (after [`crate::io::read`] has accepted the
//! file, so it is known to be well formed); the class values come from the
//! point set.

use super::write_counts;
use crate::io::PointSet;
use crate::{Error, Result};
use std::fmt;
use std::io::{BufRead, BufReader, Read};
use std::path::Path;

/// A header longer than this is not read (no PLY writer makes one).
const MAX_HEADER: usize = 1 << 20;

/// One property as declared: `float x`, `list uchar int vertex_indices`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Property {
    pub name: String,
    /// The type as spelled in the file (`float`, `uint8`, `list uchar int`).
    pub kind: String,
}

/// One element: `vertex 1000` and its properties.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Element {
    pub name: String,
    pub count: u64,
    pub properties: Vec<Property>,
}

/// Points per value of a class property.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ClassCounts {
    /// `class` or `classification`.
    pub property: String,
    /// (value, points), ascending, for the integer values present.
    pub counts: Vec<(i64, u64)>,
    /// Points whose value is not an integer.
    pub other: u64,
}

/// What a PLY header (and its class property) says.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PlyInfo {
    /// `ascii`, `binary_little_endian` or `binary_big_endian`, and version.
    pub encoding: String,
    pub elements: Vec<Element>,
    pub classes: Option<ClassCounts>,
}

/// Describes the PLY file at `path`, already read into `set`.
pub fn describe(path: &Path, set: &PointSet) -> Result<PlyInfo> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut lines = BufReader::new(file).take(MAX_HEADER as u64).split(b'\n');
    let mut info = PlyInfo {
        encoding: String::new(),
        elements: Vec::new(),
        classes: None,
    };
    loop {
        let Some(line) = lines.next() else {
            return Err(Error::malformed(path, "PLY header without end_header"));
        };
        let line = line.map_err(|e| Error::io(path, e))?;
        let line = String::from_utf8_lossy(&line);
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            ["end_header", ..] => break,
            ["format", rest @ ..] => info.encoding = rest.join(" "),
            ["element", name, count, ..] => info.elements.push(Element {
                name: name.to_string(),
                count: count.parse().unwrap_or(0),
                properties: Vec::new(),
            }),
            ["property", kind @ .., name] if !kind.is_empty() => {
                if let Some(e) = info.elements.last_mut() {
                    e.properties.push(Property {
                        name: name.to_string(),
                        kind: kind.join(" "),
                    });
                }
            }
            _ => {}
        }
    }
    info.classes = ["classification", "class"].iter().find_map(|&name| {
        let values = set.scalar(name)?;
        Some(count_classes(name, &values))
    });
    Ok(info)
}

fn count_classes(property: &str, values: &[f64]) -> ClassCounts {
    let mut counts = std::collections::BTreeMap::<i64, u64>::new();
    let mut other = 0;
    for &v in values {
        // Exactly integral and well inside i64.
        if v.fract() == 0.0 && v.abs() < 9.0e15 {
            *counts.entry(v as i64).or_default() += 1;
        } else {
            other += 1;
        }
    }
    ClassCounts {
        property: property.to_string(),
        counts: counts.into_iter().collect(),
        other,
    }
}

impl fmt::Display for PlyInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "PLY:     {}", self.encoding)?;
        for e in &self.elements {
            writeln!(f, "element {} ({}):", e.name, e.count)?;
            for p in &e.properties {
                writeln!(f, "  {:<24} {}", p.name, p.kind)?;
            }
        }
        if let Some(c) = &self.classes {
            // ASPRS names only for `classification`, the name LAS classes
            // get in a PLY file msdenoise writes.
            let heading = format!("classes ({}):", c.property);
            write_counts(f, &heading, &c.counts, c.property == "classification")?;
            if c.other > 0 {
                writeln!(f, "  not an integer: {}", c.other)?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn class_values_counted_by_integer() {
        let c = count_classes("class", &[2.0, 2.0, 6.0, 0.5, f64::NAN]);
        assert_eq!(c.counts, vec![(2, 2), (6, 1)]);
        assert_eq!(c.other, 2);
    }
}
