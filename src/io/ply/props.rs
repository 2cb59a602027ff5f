//! The vertex properties of a PLY output ([`OutProp`]): each declaration
//! (name, type as spelled) with the column its values come from, for a
//! same-format write ([`same_props`]: the input's properties, some values
//! replaced, new ones appended) or a cross-format one ([`appended`]).

use super::header::{PropDef, PropKind, VCol};
use crate::io::column::{Col, ColView, ScalarType};
use crate::io::interface::NewFields;
use crate::{Error, Result};
use std::path::Path;

/// One vertex property to write.
pub(super) struct OutProp<'a> {
    pub(super) name: String,
    pub(super) kind: OutKind<'a>,
}

pub(super) enum OutKind<'a> {
    Pos(usize, ScalarType, String),
    Scalar(ScalarType, String, ColView<'a>),
    List {
        count: ScalarType,
        count_name: String,
        item: ScalarType,
        item_name: String,
        starts: &'a [usize],
        items: ColView<'a>,
    },
}

impl OutKind<'_> {
    /// The type as it is declared in the header: `double`,
    /// `list uchar int`, ...
    pub(super) fn spelling(&self) -> String {
        match self {
            OutKind::Pos(_, _, name) | OutKind::Scalar(_, name, _) => name.clone(),
            OutKind::List {
                count_name,
                item_name,
                ..
            } => format!("list {count_name} {item_name}"),
        }
    }
}

/// The type an appended column is written with: its own, but 64-bit
/// integers that fit in 32 bits are written as `int`/`uint` (PLY has no
/// standard 64-bit types).
pub(super) fn appended_type(v: ColView<'_>) -> ScalarType {
    match v {
        ColView::U64(s) if s.iter().all(|&x| x <= u32::MAX as u64) => ScalarType::U32,
        ColView::I64(s) if s.iter().all(|&x| i32::try_from(x).is_ok()) => ScalarType::I32,
        _ => v.scalar_type(),
    }
}

pub(super) fn appended<'a>(name: &str, col: &'a Col<'a>, t: Option<ScalarType>) -> OutProp<'a> {
    let v = col.view();
    let t = t.unwrap_or_else(|| appended_type(v));
    OutProp {
        name: name.to_string(),
        kind: OutKind::Scalar(t, t.ply_name().to_string(), v),
    }
}

/// The vertex properties of a same-format write: the input's (positions
/// new, replaced fields from `nf.overrides`), then `nf.appended`, typed by
/// `types` when given (a streamed write types them over all points), else
/// by their values.
pub(super) fn same_props<'a>(
    path: &Path,
    vprops: &'a [PropDef],
    vcols: &'a [VCol],
    nf: &'a NewFields<'a>,
    types: Option<&[ScalarType]>,
) -> Result<Vec<OutProp<'a>>> {
    let mut props = Vec::new();
    for (p, c) in vprops.iter().zip(vcols) {
        let over = nf.overrides.iter().find(|(n, _)| *n == p.name);
        let kind = match (&p.kind, c) {
            (PropKind::Scalar(t, tn), VCol::Pos(a)) => OutKind::Pos(*a, *t, tn.clone()),
            (PropKind::Scalar(t, tn), VCol::Scalar(c)) => OutKind::Scalar(
                *t,
                tn.clone(),
                over.map_or_else(|| c.view(), |(_, o)| o.view()),
            ),
            (
                PropKind::List {
                    count,
                    count_name,
                    item,
                    item_name,
                },
                VCol::List { starts, items },
            ) => {
                if over.is_some() {
                    return Err(Error::InvalidParameter {
                        name: "extras",
                        what: format!(
                            "{}: vertex property '{}' is a list and cannot be replaced",
                            path.display(),
                            p.name
                        ),
                    });
                }
                OutKind::List {
                    count: *count,
                    count_name: count_name.clone(),
                    item: *item,
                    item_name: item_name.clone(),
                    starts,
                    items: items.view(),
                }
            }
            _ => unreachable!("vertex columns match their declarations"),
        };
        props.push(OutProp {
            name: p.name.clone(),
            kind,
        });
    }
    for (k, (name, col)) in nf.appended.iter().enumerate() {
        props.push(appended(name, col, types.and_then(|t| t.get(k).copied())));
    }
    Ok(props)
}
