//! [`LasData`]: everything of a LAS/LAZ file read whole but the positions
//! (the header with every EVLR, the raw point records, the record's
//! fields), and the fields read, replaced and exported by name.

use super::fields::{ExtraDim, StdField};
use crate::io::column::{ColumnData, Num};
use ::las::{Header, PointData};

/// Everything of a LAS/LAZ file except the positions.
#[derive(Clone)]
pub(crate) struct LasData {
    pub(super) header: Header,
    pub(super) points: PointData,
    pub(super) std: Vec<StdField>,
    pub(super) dims: Vec<ExtraDim>,
    /// The input header's legacy point counts, kept by same-format writes.
    pub(super) legacy: super::header::LegacyCounts,
}

impl LasData {
    pub(crate) fn is_compressed(&self) -> bool {
        self.header.point_format().is_compressed
    }

    fn records(&self) -> std::slice::ChunksExact<'_, u8> {
        self.points
            .raw_bytes()
            .chunks_exact(self.points.record_len())
    }

    fn dim(&self, name: &str) -> Option<&ExtraDim> {
        self.dims.iter().find(|d| d.name == name && d.ty.is_some())
    }

    fn std_field(&self, name: &str) -> Option<StdField> {
        self.std.iter().find(|f| f.name == name).copied()
    }

    pub(crate) fn has_field(&self, name: &str) -> bool {
        self.dim(name).is_some() || self.std_field(name).is_some()
    }

    pub(crate) fn scalar(&self, name: &str) -> Option<Vec<f64>> {
        if let Some(d) = self.dim(name) {
            return self.records().map(|r| d.get(r).map(Num::to_f64)).collect();
        }
        let f = self.std_field(name)?;
        Some(self.records().map(|r| f.get(r).to_f64()).collect())
    }

    pub(crate) fn scalar_names(&self) -> Vec<String> {
        let mut names: Vec<String> = self.std.iter().map(|f| f.name.to_string()).collect();
        for d in &self.dims {
            if d.ty.is_some() && !names.contains(&d.name) {
                names.push(d.name.clone());
            }
        }
        names
    }

    pub(crate) fn set_scalar(&mut self, name: &str, values: &[f64]) -> Option<Result<(), String>> {
        let len = self.points.record_len();
        let n = self.points.len();
        enum Target {
            Dim(ExtraDim),
            Std(StdField),
        }
        let target = match self.dim(name) {
            Some(d) => Target::Dim(d.clone()),
            None => Target::Std(self.std_field(name)?),
        };
        // Check every value before changing anything.
        let mut scratch = self.points.raw_bytes().get(..len).map(<[u8]>::to_vec);
        for (i, &v) in values.iter().enumerate() {
            let Some(rec) = scratch.as_deref_mut() else {
                break;
            };
            let ok = match &target {
                Target::Dim(d) => d.set(rec, Num::F(v)),
                Target::Std(f) => f.set(rec, Num::F(v)),
            };
            if !ok {
                return Some(Err(format!(
                    "value {v} of point {i} cannot be stored exactly in the LAS field"
                )));
            }
        }
        scratch.take();
        let bytes = self.points.resize_for(n);
        for (rec, &v) in bytes.chunks_exact_mut(len).zip(values) {
            match &target {
                Target::Dim(d) => d.set(rec, Num::F(v)),
                Target::Std(f) => f.set(rec, Num::F(v)),
            };
        }
        Some(Ok(()))
    }

    /// Standard fields and typed extra-bytes fields as columns.
    pub(crate) fn export(&self) -> Vec<(String, ColumnData)> {
        let n = self.points.len();
        let mut out: Vec<(String, ColumnData)> = Vec::new();
        for f in &self.std {
            let mut c = ColumnData::with_capacity(f.export_type(), n);
            for r in self.records() {
                c.push_num(f.get(r));
            }
            out.push((f.name.to_string(), c));
        }
        for d in &self.dims {
            let Some(t) = d.export_type() else { continue };
            let mut c = ColumnData::with_capacity(t, n);
            for r in self.records() {
                if let Some(v) = d.get(r) {
                    c.push_num(v);
                }
            }
            if let Some(slot) = out.iter_mut().find(|(nm, _)| *nm == d.name) {
                slot.1 = c;
            } else {
                out.push((d.name.clone(), c));
            }
        }
        out
    }
}

impl std::fmt::Debug for LasData {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LasData")
            .field("format", self.header.point_format())
            .field("points", &self.points.len())
            .finish()
    }
}
