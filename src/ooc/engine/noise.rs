//! The noise estimate over tiles, and the automatic settings from it:
//! [`crate::core::resolve`] for a cloud that is not in memory.
//!
//! The in-memory estimate ([`noise::estimate`]) takes every sample point's
//! k0-neighbourhood in the whole cloud. Here each bin loads its points with
//! a halo and gives the terms of its samples whose k0-ball lies in what it
//! loaded; a sample that fails (an outlier far from its bin's surface) is
//! retaken alone, in a ball around it that grows until the ball holds its
//! neighbourhood. So every sample's terms are those of the whole cloud, and
//! the median, which does not depend on their order, is the same.

use super::halo::{Points, Shape, Skip};
use super::prefetch::prefetch;
use super::regions::Failed;
use super::Engine;
use crate::core::geom::Vec3;
use crate::core::neighbors::NeighborIndex;
use crate::core::noise::{self, NoiseEstimate, SampleTerms};
use crate::core::Settings;
use crate::Result;
use std::collections::{HashMap, HashSet};

/// One bin's share of a noise sweep: its samples, the points loaded for
/// them and the shape they were loaded from (`None`: no sample in the bin).
struct BinSamples {
    samples: Vec<(u64, Vec3)>,
    loaded: Points,
    shape: Option<Shape>,
}

/// What one sweep keeps of every sample at size `k`: where a later round
/// may read it at a smaller k (a retake's sweep), the sample and its `k`
/// neighbours' positions in row order (`k + 1` a sample), copied out of the
/// bins, which answer any smaller k without another sweep (the
/// neighbourhood at a smaller k is a prefix); else only the terms at `k`
/// (three numbers a sample, whatever k: the copies would be 25 MB at
/// k = 256).
struct Neighbourhoods {
    k: usize,
    kept: Kept,
}

enum Kept {
    Copies(Vec<Vec3>),
    Terms(Vec<SampleTerms>),
}

impl Neighbourhoods {
    fn new(k: usize, copied: bool) -> Neighbourhoods {
        let kept = if copied {
            Kept::Copies(Vec::new())
        } else {
            Kept::Terms(Vec::new())
        };
        Neighbourhoods { k, kept }
    }

    /// Adds a sample at `centre` with neighbours `nb` (local indices into
    /// `positions`).
    fn push(&mut self, positions: &[Vec3], centre: usize, nb: &[u32]) {
        debug_assert_eq!(nb.len(), self.k);
        match &mut self.kept {
            Kept::Copies(points) => {
                points.push(positions[centre]);
                points.extend(nb.iter().map(|&j| positions[j as usize]));
            }
            Kept::Terms(terms) => terms.push(noise::neighbourhood_terms(positions, centre, nb)),
        }
    }

    fn samples(&self) -> usize {
        match &self.kept {
            Kept::Copies(points) => points.len() / (self.k + 1),
            Kept::Terms(terms) => terms.len(),
        }
    }

    /// Whether the terms at size `k` can be read without a sweep.
    fn answers(&self, k: usize) -> bool {
        match self.kept {
            Kept::Copies(_) => k <= self.k,
            Kept::Terms(_) => k == self.k,
        }
    }

    /// The terms of every sample at size `k`, which it must
    /// [`answer`](Neighbourhoods::answers).
    fn terms(&self, k: usize) -> Vec<SampleTerms> {
        use rayon::prelude::*;
        debug_assert!(self.answers(k));
        match &self.kept {
            Kept::Copies(points) => {
                // The first k neighbours of each copy, after its sample.
                let nb: Vec<u32> = (1..=k as u32).collect();
                points
                    .par_chunks(self.k + 1)
                    .map(|n| noise::neighbourhood_terms(n, 0, &nb))
                    .collect()
            }
            Kept::Terms(terms) => terms.clone(),
        }
    }
}

/// Bytes of one sample's neighbourhood at size `k`.
fn neighbourhood_bytes(k: usize) -> u64 {
    ((k + 1) * std::mem::size_of::<Vec3>()) as u64
}

impl Engine<'_> {
    /// [`crate::core::resolve`] over tiles: the noise estimate where an
    /// automatic choice needs it, then the settings.
    pub(super) fn resolve(&mut self) -> Result<Settings> {
        if let Some(p) = &self.options.part {
            return Ok(Settings::from_estimate(self.params, p.noise));
        }
        let noise = if self.params.needs_noise_estimate() && self.scan.taking_part > 1 {
            Some(self.noise_estimate()?)
        } else {
            None
        };
        Ok(Settings::from_estimate(self.params, noise))
    }

    /// The noise estimate of [`noise::estimate`], over tiles: each sample
    /// point's terms from a region where its k0-neighbourhood is complete.
    /// As in memory, the first sweep over the bins asks for exactly
    /// [`noise::START_K`] neighbours and a retake for [`noise::retake_k`],
    /// whose prefixes answer the rounds after it without a sweep (fandisk
    /// at 1 M points, k = 128: 4 sweeps became 3), while the copied
    /// neighbourhoods fit an eighth of the budget (else a retake asks for
    /// exactly the k it needs, and every sweep at exactly its round's k
    /// keeps only the terms).
    fn noise_estimate(&mut self) -> Result<NoiseEstimate> {
        let stride = noise::sample_stride(self.scan.taking_part);
        let n_finite = self.scan.taking_part as usize;
        let mut k = noise::START_K;
        let mut held: Option<Neighbourhoods> = None;
        loop {
            let kk = self.k_eff(k);
            let answered = held.as_ref().is_some_and(|h| h.answers(kk));
            if !answered {
                let ask = match &held {
                    None => kk,
                    Some(h) => {
                        let generous = self.k_eff(noise::retake_k(k));
                        let bytes = h.samples() as u64 * neighbourhood_bytes(generous);
                        if bytes <= self.options.memory / 8 {
                            generous
                        } else {
                            kk
                        }
                    }
                };
                drop(held.take());
                self.report.noise_sweeps += 1;
                // Copies only where a later round may read them: rounds
                // only grow k, so a sweep at exactly this k keeps terms.
                held = Some(self.noise_sweep(ask, ask > kk, stride)?);
            }
            let h = held.as_ref().expect("a sweep answered this k");
            let e = NoiseEstimate::from_terms(h.terms(kk), kk);
            match noise::next_k(&e) {
                Some(bigger) if bigger < n_finite => k = bigger,
                _ => return Ok(e),
            }
        }
    }

    /// Every sample's neighbourhood at size `kk` (copied, or its terms):
    /// each bin's samples from the bin and its halo, the ones that fail
    /// there alone.
    fn noise_sweep(&self, kk: usize, copied: bool, stride: u64) -> Result<Neighbourhoods> {
        let mut held = Neighbourhoods::new(kk, copied);
        prefetch(
            self.bin_plan.tiles.len(),
            |t| self.bin_samples(t, kk, stride),
            |_, bin| {
                let failed = self.bin_neighbourhoods(bin, kk, &mut held);
                // Each failed sample alone, in a ball around it: an
                // outlier's ball crosses little of the surface.
                for f in failed {
                    self.isolated_neighbourhood(&f, kk, &mut held)?;
                }
                Ok(())
            },
        )?;
        Ok(held)
    }

    /// Bin `t`'s samples and its points with a halo of twice the estimated
    /// k-NN radius.
    fn bin_samples(&self, t: usize, kk: usize, stride: u64) -> Result<BinSamples> {
        let d = self.bins.read(t)?;
        let mut loaded = Points {
            ids: d.0.clone(),
            pos: d.1.clone(),
        };
        let samples: Vec<(u64, Vec3)> = loaded
            .ids
            .iter()
            .zip(&loaded.pos)
            .filter(|(_, &p)| noise::in_sample(p, stride))
            .map(|(&id, &p)| (id, p))
            .collect();
        if samples.is_empty() {
            return Ok(BinSamples {
                samples,
                loaded: Points::default(),
                shape: None,
            });
        }
        let w = 2.0 * self.radius_for(self.bin_spacing[t], kk);
        let shape = Shape::Box(self.expand(&self.bins.bounds[t].expect("points"), w));
        let skip = Skip {
            bin: Some(t),
            ..Skip::default()
        };
        self.load_shape(&shape, skip, &mut loaded)?;
        Ok(BinSamples {
            samples,
            loaded,
            shape: Some(shape),
        })
    }

    /// Adds the neighbourhoods of the bin's samples that are complete in
    /// what it loaded; returns the others, with their k-NN radius there
    /// (0 if unknown).
    fn bin_neighbourhoods(
        &self,
        bin: BinSamples,
        kk: usize,
        held: &mut Neighbourhoods,
    ) -> Vec<Failed> {
        let BinSamples {
            samples,
            loaded: Points { ids: li, pos: lp },
            shape,
        } = bin;
        let Some(shape) = shape else {
            return Vec::new();
        };
        // Local index of each sample in the loaded points.
        let at: HashMap<u64, u32> = samples.iter().map(|x| x.0).zip(0u32..).collect();
        let mut rows = vec![0u32; samples.len()];
        for (j, id) in li.iter().enumerate() {
            if let Some(&r) = at.get(id) {
                rows[r as usize] = j as u32;
            }
        }
        let index = NeighborIndex::new(&lp, &li);
        let graph = index.graph_of(&rows, kk);
        let mut failed = Vec::new();
        for (row, &i) in rows.iter().enumerate() {
            if graph.k == kk && shape.contains_ball(lp[i as usize], graph.radius2[row]) {
                held.push(&lp, i as usize, graph.of(row));
            } else {
                let radius = if graph.k == kk {
                    graph.radius2[row].sqrt()
                } else {
                    0.0
                };
                let (id, pos) = samples[row];
                failed.push(Failed { id, pos, radius });
            }
        }
        failed
    }

    /// Adds the neighbourhood of one sample, from a ball around it doubled
    /// until it holds the sample's neighbourhood.
    fn isolated_neighbourhood(
        &self,
        f: &Failed,
        kk: usize,
        held: &mut Neighbourhoods,
    ) -> Result<()> {
        let mut radius =
            (f.radius * (1.0 + 1e-6)).max(2.0 * self.radius_for(self.bin_spacing[0], kk));
        let skip: HashSet<u64> = [f.id].into_iter().collect();
        loop {
            let shape = Shape::Ball(f.pos, radius);
            let mut loaded = Points::default();
            loaded.push(f.id, f.pos);
            let only_others = Skip {
                ids: Some(&skip),
                ..Skip::default()
            };
            self.load_shape(&shape, only_others, &mut loaded)?;
            let graph = NeighborIndex::new(&loaded.pos, &loaded.ids).graph_of(&[0], kk);
            if graph.k == kk && shape.contains_ball(loaded.pos[0], graph.radius2[0]) {
                held.push(&loaded.pos, 0, graph.of(0));
                return Ok(());
            }
            radius = (2.0 * radius).max(self.diagonal() * 1e-9);
        }
    }
}
