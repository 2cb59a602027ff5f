//! Finalize: the positions back in global coordinates and the points that
//! took no part (non-finite or not selected) as they were (label
//! `u64::MAX`), as the in-memory path leaves them; and the whole result for
//! a source of which no point takes part, the core's early return.

use super::super::source::Input;
use super::super::spill::TempDir;
use super::super::store::Store;
use super::arrays::{Results, StatusByte};
use super::{OocReport, Outcome};
use crate::core::geom::{self, Vec3};
use crate::core::{Method, Params, Settings};
use crate::Result;

/// One pass over the source: the output of each point taking part moved
/// from local to global coordinates (`origin` added) under the surface
/// test's rule ([`crate::core::SurfaceTest::output`]: the status array becomes the final
/// status), each other one copied.
pub(super) fn finalize(
    source: Input<'_>,
    origin: Vec3,
    settings: &Settings,
    out: &mut Results,
) -> Result<()> {
    let pos = out.positions.as_mut_slice();
    let mut ls = out.labels.as_mut().map(|l| l.as_mut_slice());
    let status = out.status.as_mut_slice();
    // The status the passes left: the first pass's sorting, if it ran.
    let last_pass = settings.iterations.min(1);
    let test = settings.surface.as_ref();
    source.for_each_chunk(&mut |start, chunk, takes| {
        let s = start as usize;
        for (j, p) in chunk.iter().enumerate() {
            if takes[j] {
                match test {
                    Some(t) => {
                        let st = StatusByte::read(status[s + j], last_pass);
                        let (o, st) = t.output(*p, pos[s + j], origin, st);
                        pos[s + j] = o;
                        status[s + j] = st as u8;
                    }
                    None => pos[s + j] = geom::add(pos[s + j], origin),
                }
            } else {
                pos[s + j] = *p;
                if let Some(l) = ls.as_mut() {
                    l[s + j] = u64::MAX;
                }
            }
        }
        Ok(())
    })
}

/// The result for a source of which no point takes part: the core's early
/// return.
pub(super) fn none_taking_part(
    source: Input<'_>,
    params: &Params,
    temp: Option<TempDir>,
) -> Result<Outcome> {
    let n = source.len() as usize;
    let mut positions = Store::<Vec3>::anon(n)?;
    let mut non_finite = 0u64;
    {
        let out = positions.as_mut_slice();
        source.for_each_chunk(&mut |start, chunk, _| {
            out[start as usize..start as usize + chunk.len()].copy_from_slice(chunk);
            non_finite += chunk
                .iter()
                .filter(|p| !super::super::scan::finite(p))
                .count() as u64;
            Ok(())
        })?;
    }
    let labels = if params.method == Method::MeanShift {
        let mut l = Store::<u64>::anon(n)?;
        l.as_mut_slice().fill(u64::MAX);
        Some(l)
    } else {
        None
    };
    Ok(Outcome {
        settings: Settings::explicit(
            params.clone(),
            params.k.unwrap_or(12),
            params.iterations.unwrap_or(1),
            1.0,
        ),
        report: OocReport {
            points: n as u64,
            non_finite,
            ..Default::default()
        },
        positions,
        normals: Store::anon(n)?,
        labels,
        status: None,
        temp,
        tainted: 0,
        sample_points: 0,
    })
}
