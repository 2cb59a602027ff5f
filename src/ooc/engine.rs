//! The tiled engine: bin → noise estimate → regions → per-pass sweeps →
//! label merge → finalize. It gives bit for bit what
//! [`crate::core::denoise`] gives on the whole cloud.
//!
//! # Why the results are exact
//!
//! Every point is the interior point of exactly one *region*: a tile, or a
//! fallback region holding the points a tile could not finish. A region
//! holds its interior, every point of the cloud inside its *loaded box*
//! (halo), and its k-NN graph, built once on the input positions. A point's
//! neighbourhood is complete when its k-NN ball lies in the loaded box; each
//! step of a pass needs one more hop of completeness ([`HOPS`] per sweep).
//! Interior points that do not have them go to a fallback region whose box
//! is wider by at least their own k-NN radius, so one isolated outlier makes
//! one small extra region instead of a wide halo for everyone.
//!
//! # Why one sweep per pass
//!
//! The range bandwidth of a pass is a global mean (exact integer sums), and
//! it is needed before step 2 of that pass can start anywhere. So each pass
//! is a sweep over all regions, and between sweeps the state is *spilled*,
//! not recomputed: each region's graph is stored once (compressed), and the
//! current position of every point lives in a per-point array (a file-backed
//! map out of core). A sweep reads a region's graph, takes the current
//! positions of all its points from the array — exact for every point,
//! since each was written by its own region in the previous sweep — runs
//! the filter with the pass's bandwidth, writes its interior's new
//! positions to the next array, and sums the next pass's bandwidth terms.
//! Because all loaded positions are exact at the start of a sweep, the halo
//! needs the reach of one pass (plus the terms), not of all passes, and
//! the k-NN search is done once, as in memory.
//!
//! # Segment labels
//!
//! Within a region a label is the smallest global id of a component in that
//! region's view. Every edge of the whole-cloud mode-similarity graph is seen
//! in the region where its first point is interior; two regions' components
//! that share a point are the same segment. So: each interior point stores
//! its region's label; each halo point gives a pair (its label here, its
//! owner's label), merged in a union-find over labels that keeps the
//! smallest as root. The root of a point's label is then the smallest id of
//! its whole-cloud component.

#![allow(clippy::too_many_arguments)]

use super::plan::Plan;
use super::scan::{finite, Scan};
use super::source::PointSource;
use super::spill::{codec, Blocks, TempDir};
use super::store::Store;
use crate::core::geom::{self, Vec3};
use crate::core::neighbors::{KnnGraph, NeighborIndex};
use crate::core::noise::{self, NoiseEstimate};
use crate::core::range::{self, Bandwidth, BandwidthSum, Range};
use crate::core::{Aabb, Clustering, Method, Params, Region, Settings};
use crate::progress::Progress;
use crate::{Error, Result};
use rayon::prelude::*;
use serde::Serialize;
use std::collections::{HashMap, HashSet};
use std::path::PathBuf;
use std::time::Instant;

/// Graph hops of completeness one sweep needs, counted the way the core
/// counts them. A sweep's ranges come from the points' own regions, exact
/// for every loaded point, so completeness starts at the trusted rows: mode
/// and influence region for the filter (2), then range and bandwidth terms
/// of the next pass (2). An upper bound for every method; a shortfall is
/// an error, never a silent difference (see `check_terms`).
pub const HOPS: usize = 4;

/// Settings of the tiled engine.
#[derive(Clone, Debug)]
pub struct Options {
    /// Bytes the program's own (anonymous) memory may use.
    pub memory: u64,
    /// Interior points per tile, forced (tests); `None`: from the budget.
    pub tile_points: Option<u64>,
    /// Spill to a temp directory made inside this one; `None`: keep bins,
    /// region states and per-point arrays in memory.
    pub spill_dir: Option<PathBuf>,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            memory: 1 << 30,
            tile_points: None,
            spill_dir: None,
        }
    }
}

/// Bytes of memory per loaded point of a region being processed, at
/// neighbourhood size `k` (measured on the core's buffers, rounded up:
/// positions twice, graph, ranges, modes, influence flags, serialized state).
pub fn bytes_per_point(k: usize) -> u64 {
    240 + 24 * k as u64
}

/// Regions in memory at once: one being loaded, one queued, one computing.
const IN_FLIGHT: u64 = 3;

/// Interior points per tile for a budget: the regions in flight (with a
/// halo of up to half the interior) get two thirds of the budget.
pub fn tile_points_for(memory: u64, k: usize) -> u64 {
    let per_region = memory * 2 / 3 / IN_FLIGHT;
    (per_region / bytes_per_point(k) * 2 / 3).max(1000)
}

/// Figures of a tiled run, for the report.
#[derive(Clone, Debug, Default, Serialize)]
pub struct OocReport {
    pub points: u64,
    pub finite: u64,
    pub grid_dims: [usize; 3],
    pub grid_cell: f64,
    pub tile_target: u64,
    pub tiles: usize,
    /// Bins the points were spilled into (tiles cut before k was known).
    pub bins: usize,
    /// Tiles as (cell box lo, hi, points).
    pub plan: Vec<([usize; 3], [usize; 3], u64)>,
    /// Regions processed per sweep (tiles and fallback regions).
    pub regions: usize,
    pub fallback_regions: usize,
    /// Interior points whose first region could not finish them.
    pub reprocessed_points: u64,
    /// Loaded points over all regions / finite points.
    pub halo_overhead: f64,
    pub loaded_points: u64,
    /// Sweeps of the noise estimate (one per neighbourhood size tried).
    pub noise_sweeps: usize,
    /// Bandwidth used per pass.
    pub bandwidths: Vec<Bandwidth>,
    pub seconds_scan: f64,
    pub seconds_bin: f64,
    pub seconds_noise: f64,
    pub seconds_regions: f64,
    pub seconds_sweeps: Vec<f64>,
    pub seconds_labels: f64,
    pub seconds_finalize: f64,
    /// Bytes of temp files at their largest.
    pub temp_bytes_peak: u64,
    /// Bin bytes raw and as stored.
    pub bin_bytes_raw: u64,
    pub bin_bytes_stored: u64,
    /// Peak resident memory seen at stage ends, from /proc/self/status.
    pub peak_rss_anon_bytes: u64,
    pub peak_rss_file_bytes: u64,
    pub vm_hwm_bytes: u64,
}

/// Resident memory now: (anonymous, file-backed, peak total) in bytes, from
/// `/proc/self/status`; zeros where unavailable.
pub fn rss() -> (u64, u64, u64) {
    let Ok(s) = std::fs::read_to_string("/proc/self/status") else {
        return (0, 0, 0);
    };
    let field = |name: &str| {
        s.lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse::<u64>().ok())
            .map_or(0, |kb| kb * 1024)
    };
    (field("RssAnon:"), field("RssFile:"), field("VmHWM:"))
}

/// The outcome: per-point arrays by original index.
pub struct Outcome {
    pub settings: Settings,
    pub report: OocReport,
    /// New positions (non-finite inputs as they were).
    pub positions: Store<Vec3>,
    /// Output normals (zero for non-finite inputs).
    pub normals: Store<Vec3>,
    /// Segment labels (`u64::MAX` for non-finite inputs), for the mean-shift
    /// method with at least one pass.
    pub labels: Option<Store<u64>>,
    /// The temp directory, alive as long as the file-backed arrays are.
    pub temp: Option<TempDir>,
}

/// One region as stored between sweeps.
///
/// Stored: the global ids, the interior count and the graph, whose rows the
/// engine has already judged (a trusted row has a finite radius, an
/// untrusted one an infinite radius, and the region's loaded box is
/// [`UNBOUNDED`]), so one flag per row is all the radii say. Not stored: the
/// input positions, which a sweep replaces by the current ones anyway.
struct RegionState {
    ids: Vec<u64>,
    /// Input positions (local), while the region is being built; empty
    /// when decoded.
    pos0: Vec<Vec3>,
    n_interior: usize,
    graph: KnnGraph,
}

/// Appends `v` as `W` byte planes (all first bytes, then all second bytes,
/// ...): the high bytes of small numbers are runs of zeros that zstd's
/// fastest levels compress to almost nothing.
fn put_planes<const W: usize>(out: &mut Vec<u8>, v: impl ExactSizeIterator<Item = [u8; W]>) {
    let n = v.len();
    let at = out.len();
    out.resize(at + n * W, 0);
    let (_, planes) = out.split_at_mut(at);
    for (i, bytes) in v.enumerate() {
        for (b, &x) in bytes.iter().enumerate() {
            planes[b * n + i] = x;
        }
    }
}

/// The `n` values of `W` byte planes at the front of `buf`.
fn get_planes<const W: usize>(buf: &[u8], n: usize) -> impl Iterator<Item = [u8; W]> + '_ {
    (0..n).map(move |i| std::array::from_fn(|b| buf[b * n + i]))
}

/// Neighbour `j` of row `i` as a zigzag delta: rows are in spatial order,
/// so neighbours are near in index and the deltas small.
#[inline]
fn zigzag(i: usize, j: u32) -> u32 {
    let d = j as i64 - i as i64;
    ((d << 1) ^ (d >> 63)) as u32
}

#[inline]
fn unzigzag(i: usize, z: u32) -> u32 {
    let d = (z >> 1) as i64 ^ -((z & 1) as i64);
    (i as i64 + d) as u32
}

impl RegionState {
    fn encode(&self) -> Vec<u8> {
        let n = self.ids.len();
        let k = self.graph.k;
        let mut b = Vec::with_capacity(24 + n * (9 + 4 * k));
        codec::put_u64(&mut b, n as u64);
        codec::put_u64(&mut b, self.n_interior as u64);
        codec::put_u64(&mut b, k as u64);
        put_planes(&mut b, self.ids.iter().map(|id| id.to_le_bytes()));
        b.extend(self.graph.radius2.iter().map(|r| r.is_finite() as u8));
        put_planes(
            &mut b,
            self.graph
                .neighbors
                .iter()
                .enumerate()
                .map(|(x, &j)| zigzag(x / k.max(1), j).to_le_bytes()),
        );
        b
    }

    fn decode(buf: &[u8]) -> Result<RegionState> {
        let bad = || Error::InvalidParameter {
            name: "tmp-dir",
            what: "a region state file in the temp directory is corrupt".into(),
        };
        if buf.len() < 24 {
            return Err(bad());
        }
        let mut r = codec::Reader::new(buf);
        let n = r.u64() as usize;
        let n_interior = r.u64() as usize;
        let k = r.u64() as usize;
        let need = n
            .checked_mul(9 + 4 * k)
            .and_then(|x| x.checked_add(24))
            .ok_or_else(bad)?;
        if buf.len() != need || n_interior > n {
            return Err(bad());
        }
        let body = &buf[24..];
        let ids: Vec<u64> = get_planes(body, n).map(u64::from_le_bytes).collect();
        let body = &body[8 * n..];
        let radius2: Vec<f64> = body[..n]
            .iter()
            .map(|&f| if f != 0 { 0.0 } else { f64::INFINITY })
            .collect();
        let body = &body[n..];
        let neighbors: Vec<u32> = get_planes(body, n * k)
            .enumerate()
            .map(|(x, z)| unzigzag(x / k.max(1), u32::from_le_bytes(z)))
            .collect();
        if neighbors.iter().any(|&j| j as usize >= n) {
            return Err(bad());
        }
        Ok(RegionState {
            ids,
            pos0: Vec::new(),
            n_interior,
            graph: KnnGraph {
                k,
                neighbors,
                radius2,
            },
        })
    }

    /// The core's region over the state at the given positions (local
    /// order), consuming the state.
    fn into_region(self, positions: Vec<Vec3>) -> Region {
        Region::with_graph(
            positions,
            self.ids,
            self.n_interior,
            Some(UNBOUNDED),
            self.graph,
        )
    }
}

/// `ok[i]` and `ok[j]` for every neighbour `j`: one hop of completeness
/// (the core's rule).
fn hop(ok: &[bool], graph: &KnnGraph) -> Vec<bool> {
    (0..ok.len())
        .into_par_iter()
        .map(|i| ok[i] && graph.of(i).iter().all(|&j| ok[j as usize]))
        .collect()
}

/// How the cell box of tile `a` lies to that of tile `b`.
enum CellRelation {
    Inside,
    Apart,
    Partly,
}

fn cell_relation(a: &super::plan::Tile, b: &super::plan::Tile) -> CellRelation {
    if (0..3).any(|x| a.hi[x] <= b.lo[x] || b.hi[x] <= a.lo[x]) {
        CellRelation::Apart
    } else if (0..3).all(|x| b.lo[x] <= a.lo[x] && a.hi[x] <= b.hi[x]) {
        CellRelation::Inside
    } else {
        CellRelation::Partly
    }
}

fn intersects(a: &Aabb, b: &Aabb) -> bool {
    (0..3).all(|i| a.min[i] <= b.max[i] && b.min[i] <= a.max[i])
}

/// The loaded box of stored regions: every row's completeness is decided
/// when the region is built and written into its radius (infinite = not
/// complete), so the core's box test only has to pass finite radii.
const UNBOUNDED: Aabb = Aabb {
    min: [-f64::MAX; 3],
    max: [f64::MAX; 3],
};

/// A set inside which every point of the cloud was loaded.
#[derive(Clone, Debug)]
enum Shape {
    /// A closed box (sides may be unbounded where it reaches past the cloud).
    Box(Aabb),
    /// A closed ball: centre, radius.
    Ball(Vec3, f64),
    /// Every point in any of the parts.
    Union(Vec<Shape>),
}

/// Relative slack on k-NN radii in containment tests: the tree's distances
/// are of rotated coordinates whose rotation is rounded, so they may differ
/// from true distances in the last 7 digits.
const RADIUS_SLACK: f64 = 1e-6;

impl Shape {
    /// Whether point `q` is in the set (so it was loaded).
    #[inline]
    fn holds(&self, q: &Vec3) -> bool {
        match self {
            Shape::Box(b) => (0..3).all(|a| q[a] >= b.min[a] && q[a] <= b.max[a]),
            Shape::Ball(c, r) => geom::dist2(*q, *c) <= r * r,
            Shape::Union(parts) => parts.iter().any(|s| s.holds(q)),
        }
    }

    /// Whether the k-NN ball (squared radius `r2`) of `p` lies in the set,
    /// with slack: then `p`'s neighbours among the loaded points are its
    /// neighbours in the whole cloud.
    #[inline]
    fn contains_ball(&self, p: Vec3, r2: f64) -> bool {
        let r = r2.sqrt() * (1.0 + RADIUS_SLACK) + 1e-12;
        match self {
            Shape::Box(b) => b.contains_ball(p, r),
            Shape::Ball(c, big) => geom::norm(geom::sub(p, *c)) + r <= big * (1.0 - 1e-12),
            // Conservative: the ball inside one part.
            Shape::Union(parts) => parts.iter().any(|s| s.contains_ball(p, r2)),
        }
    }

    /// The boxes and balls the shape is the union of.
    fn primitives<'s>(&'s self, out: &mut Vec<&'s Shape>) {
        match self {
            Shape::Union(parts) => parts.iter().for_each(|p| p.primitives(out)),
            _ => out.push(self),
        }
    }

    fn bbox(&self) -> Aabb {
        match self {
            Shape::Box(b) => *b,
            Shape::Ball(c, r) => Aabb {
                min: [c[0] - r, c[1] - r, c[2] - r],
                max: [c[0] + r, c[1] + r, c[2] + r],
            },
            Shape::Union(parts) => parts
                .iter()
                .map(Shape::bbox)
                .reduce(|a, b| Aabb {
                    min: [0, 1, 2].map(|i| a.min[i].min(b.min[i])),
                    max: [0, 1, 2].map(|i| a.max[i].max(b.max[i])),
                })
                .unwrap_or(Aabb {
                    min: [0.0; 3],
                    max: [-1.0; 3],
                }),
        }
    }
}

/// Loaded points bucketed in a uniform grid, so that the points of a small
/// shape are found without testing every loaded point (a tile's fallback
/// groups each gather theirs from the whole tile's points).
struct PointGrid {
    cell: f64,
    /// Point indices sorted by cell.
    sorted: Vec<u32>,
    /// Each occupied cell's range in `sorted`.
    cells: HashMap<[i64; 3], (u32, u32)>,
    /// Smallest and largest occupied cell per axis.
    lo: [i64; 3],
    hi: [i64; 3],
}

impl PointGrid {
    fn new(pos: &[Vec3], cell: f64) -> PointGrid {
        let cell = cell.max(f64::MIN_POSITIVE);
        let key = |p: &Vec3| p.map(|v| (v / cell).floor() as i64);
        let mut keyed: Vec<([i64; 3], u32)> = pos
            .par_iter()
            .enumerate()
            .map(|(i, p)| (key(p), i as u32))
            .collect();
        keyed.par_sort_unstable();
        let mut cells = HashMap::new();
        let (mut lo, mut hi) = ([i64::MAX; 3], [i64::MIN; 3]);
        let mut start = 0usize;
        for i in 1..=keyed.len() {
            if i == keyed.len() || keyed[i].0 != keyed[start].0 {
                let c = keyed[start].0;
                for a in 0..3 {
                    lo[a] = lo[a].min(c[a]);
                    hi[a] = hi[a].max(c[a]);
                }
                cells.insert(c, (start as u32, i as u32));
                start = i;
            }
        }
        PointGrid {
            cell,
            sorted: keyed.into_iter().map(|(_, i)| i).collect(),
            cells,
            lo,
            hi,
        }
    }

    /// Indices of the points of `pos` (the positions the grid was built
    /// on) in `shape`, ascending (the order a scan of all points gives).
    fn gather(&self, pos: &[Vec3], shape: &Shape) -> Vec<u32> {
        let mut parts = Vec::new();
        shape.primitives(&mut parts);
        let mut out = Vec::new();
        for part in parts {
            let b = part.bbox();
            let c0: [i64; 3] = [0, 1, 2].map(|a| {
                let v = (b.min[a] / self.cell).floor();
                (if v.is_finite() { v as i64 } else { i64::MIN }).max(self.lo[a])
            });
            let c1: [i64; 3] = [0, 1, 2].map(|a| {
                let v = (b.max[a] / self.cell).floor();
                (if v.is_finite() { v as i64 } else { i64::MAX }).min(self.hi[a])
            });
            if (0..3).any(|a| c0[a] > c1[a]) {
                continue;
            }
            let span: u128 = (0..3).map(|a| (c1[a] - c0[a] + 1) as u128).product();
            let mut take = |&(s, e): &(u32, u32)| {
                out.extend(
                    self.sorted[s as usize..e as usize]
                        .iter()
                        .copied()
                        .filter(|&i| part.holds(&pos[i as usize])),
                );
            };
            if span > self.cells.len() as u128 {
                for (c, range) in &self.cells {
                    if (0..3).all(|a| c0[a] <= c[a] && c[a] <= c1[a]) {
                        take(range);
                    }
                }
            } else {
                for z in c0[2]..=c1[2] {
                    for y in c0[1]..=c1[1] {
                        for x in c0[0]..=c1[0] {
                            if let Some(range) = self.cells.get(&[x, y, z]) {
                                take(range);
                            }
                        }
                    }
                }
            }
        }
        out.sort_unstable();
        out.dedup();
        out
    }
}

/// Loaded points with their grid.
struct GriddedPoints {
    ids: Vec<u64>,
    pos: Vec<Vec3>,
    grid: PointGrid,
}

impl GriddedPoints {
    fn new(ids: Vec<u64>, pos: Vec<Vec3>, cell: f64) -> GriddedPoints {
        let grid = PointGrid::new(&pos, cell);
        GriddedPoints { ids, pos, grid }
    }
}

/// The points kept in `held` if they cover box `b`, else `fetch(b)`'s,
/// kept in their place.
fn points_covering<'h>(
    held: &'h mut Option<(Aabb, GriddedPoints)>,
    b: &Aabb,
    fetch: impl FnOnce(&Aabb) -> Result<GriddedPoints>,
) -> Result<&'h GriddedPoints> {
    if !held.as_ref().is_some_and(|(h, _)| covers(h, b)) {
        *held = Some((*b, fetch(b)?));
    }
    Ok(&held.as_ref().expect("filled above").1)
}

/// An interior point a region could not finish: (id, position) and its
/// k-NN radius there (an upper bound of the true one; 0 if unknown).
type Failed = ((u64, Vec3), f64);

/// Whether `MSDENOISE_DEBUG_OOC` asks for diagnostics on stderr.
fn debug() -> bool {
    std::env::var_os("MSDENOISE_DEBUG_OOC").is_some()
}

/// Bytes of one binned point: id and local xyz.
const RECORD: usize = 32;

/// Points binned by tile.
struct Bins {
    blocks: Blocks,
    /// Bounds of each tile's points (local).
    bounds: Vec<Option<Aabb>>,
    counts: Vec<u64>,
    /// Bins decoded lately: a tile's load reads its bins and those around,
    /// and the next tile, its neighbour in the plan, reads most of them again.
    cache: std::sync::Mutex<BinCache>,
}

/// A decoded bin: ids and local positions.
type Decoded = std::sync::Arc<(Vec<u64>, Vec<Vec3>)>;

/// The last bins decoded, up to a number of points (least recently used
/// out first).
#[derive(Default)]
struct BinCache {
    capacity: usize,
    held: usize,
    order: std::collections::VecDeque<usize>,
    map: HashMap<usize, Decoded>,
}

impl Bins {
    fn read(&self, t: usize) -> Result<Decoded> {
        {
            let mut c = self.cache.lock().unwrap_or_else(|p| p.into_inner());
            if let Some(d) = c.map.get(&t).cloned() {
                if let Some(at) = c.order.iter().position(|&x| x == t) {
                    c.order.remove(at);
                }
                c.order.push_back(t);
                return Ok(d);
            }
        }
        let n = self.counts[t] as usize;
        let mut ids = Vec::with_capacity(n);
        let mut pos = Vec::with_capacity(n);
        for block in self.blocks.read(t)? {
            let mut r = codec::Reader::new(&block);
            while !r.done() {
                ids.push(r.u64());
                pos.push([r.f64(), r.f64(), r.f64()]);
            }
        }
        let d: Decoded = std::sync::Arc::new((ids, pos));
        let mut c = self.cache.lock().unwrap_or_else(|p| p.into_inner());
        if n <= c.capacity && !c.map.contains_key(&t) {
            while c.held + n > c.capacity {
                let Some(old) = c.order.pop_front() else {
                    break;
                };
                if let Some(o) = c.map.remove(&old) {
                    c.held -= o.0.len();
                }
            }
            c.held += n;
            c.order.push_back(t);
            c.map.insert(t, d.clone());
        }
        Ok(d)
    }

    /// Empties the cache (its memory goes back to the sweeps).
    fn forget(&self) {
        let mut c = self.cache.lock().unwrap_or_else(|p| p.into_inner());
        let capacity = c.capacity;
        *c = BinCache {
            capacity,
            ..Default::default()
        };
    }
}

/// Running state of one tiled run.
struct Engine<'a> {
    params: &'a Params,
    options: &'a Options,
    scan: Scan,
    /// The tiles the bins were cut for.
    bin_plan: Plan,
    /// The processing tiles (the bins' plan until k is known).
    plan: Plan,
    bins: Bins,
    temp: Option<TempDir>,
    report: OocReport,
    /// Spacing estimate per tile from the grid, times the calibration.
    tile_spacing: Vec<f64>,
    bin_spacing: Vec<f64>,
}

/// Runs the tiled engine on `source`.
pub fn run(
    source: &dyn PointSource,
    params: &Params,
    options: &Options,
    progress: &dyn Progress,
) -> Result<Outcome> {
    params.validate()?;
    let t = Instant::now();
    let n_total = source.len();
    let temp = match &options.spill_dir {
        Some(d) => Some(TempDir::new(d)?),
        None => None,
    };
    let Some(scan) = Scan::run(source)? else {
        return all_non_finite(source, params, temp);
    };
    let mut report = OocReport {
        points: n_total,
        finite: scan.finite,
        grid_dims: scan.grid.dims,
        grid_cell: scan.grid.cell,
        seconds_scan: t.elapsed().as_secs_f64(),
        ..Default::default()
    };
    // Bins are cut before k is known (it may come from the noise estimate
    // over them): small, for the largest automatic k; the processing tiles
    // are cut again once k is known, each reading the bins it overlaps.
    let target = options
        .tile_points
        .unwrap_or_else(|| tile_points_for(options.memory, params.k.unwrap_or(64)));
    let plan = Plan::new(&scan.grid, target);

    let t = Instant::now();
    let bins = bin(source, &scan, &plan, temp.as_ref(), options.memory)?;
    report.seconds_bin = t.elapsed().as_secs_f64();
    report.bin_bytes_raw = bins
        .blocks
        .raw_bytes
        .load(std::sync::atomic::Ordering::Relaxed);
    report.bin_bytes_stored = bins
        .blocks
        .stored_bytes
        .load(std::sync::atomic::Ordering::Relaxed);

    let bin_spacing = spacing_guesses(&scan, &plan);
    let mut e = Engine {
        params,
        options,
        scan,
        bin_plan: plan.clone(),
        plan,
        bins,
        temp,
        report,
        tile_spacing: bin_spacing.clone(),
        bin_spacing,
    };
    e.sample_memory();
    // Peak resident memory, sampled every 100 ms while the engine runs.
    let stop = std::sync::atomic::AtomicBool::new(false);
    let peak = (
        std::sync::atomic::AtomicU64::new(0),
        std::sync::atomic::AtomicU64::new(0),
    );
    let result = std::thread::scope(|s| {
        s.spawn(|| {
            use std::sync::atomic::Ordering::Relaxed;
            while !stop.load(Relaxed) {
                let (anon, file, _) = rss();
                peak.0.fetch_max(anon, Relaxed);
                peak.1.fetch_max(file, Relaxed);
                std::thread::sleep(std::time::Duration::from_millis(100));
            }
        });
        let r = e.run(source, progress);
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        r
    });
    result.map(|mut out| {
        use std::sync::atomic::Ordering::Relaxed;
        let r = &mut out.report;
        r.peak_rss_anon_bytes = r.peak_rss_anon_bytes.max(peak.0.load(Relaxed));
        r.peak_rss_file_bytes = r.peak_rss_file_bytes.max(peak.1.load(Relaxed));
        out
    })
}

/// A guess of the point spacing around each tile, from the grid: for the
/// finest power-of-two coarsening of the grid in which the coarse cell at
/// the tile's centre holds at least 16 points, `cell / sqrt(points)` (a
/// surface crossing the cell). Only the first halo width comes from it;
/// completeness is measured, not trusted.
fn spacing_guesses(scan: &Scan, plan: &Plan) -> Vec<f64> {
    let g = &scan.grid;
    // Pyramid of counts: level l has cells 2^l grid cells wide.
    let mut levels: Vec<([usize; 3], Vec<u64>)> =
        vec![(g.dims, g.counts.iter().map(|&c| c as u64).collect())];
    while levels.last().is_some_and(|(d, _)| d.iter().any(|&x| x > 1)) {
        let (d, c) = levels.last().expect("non-empty");
        let nd = d.map(|x| x.div_ceil(2));
        let mut nc = vec![0u64; nd[0] * nd[1] * nd[2]];
        for z in 0..d[2] {
            for y in 0..d[1] {
                for x in 0..d[0] {
                    nc[x / 2 + nd[0] * (y / 2 + nd[1] * (z / 2))] += c[x + d[0] * (y + d[1] * z)];
                }
            }
        }
        levels.push((nd, nc));
    }
    plan.tiles
        .iter()
        .map(|tile| {
            let centre = [0, 1, 2].map(|a| (tile.lo[a] + tile.hi[a]) / 2);
            for (l, (d, c)) in levels.iter().enumerate() {
                let cc = centre.map(|x| x >> l);
                let n = c[cc[0].min(d[0] - 1)
                    + d[0] * (cc[1].min(d[1] - 1) + d[1] * cc[2].min(d[2] - 1))];
                if n >= 16 || l + 1 == levels.len() {
                    return g.cell * (1u64 << l) as f64 / (n.max(1) as f64).sqrt();
                }
            }
            g.cell
        })
        .collect()
}

fn bbox_union(a: &Aabb, b: &Aabb) -> Aabb {
    Aabb {
        min: [0, 1, 2].map(|i| a.min[i].min(b.min[i])),
        max: [0, 1, 2].map(|i| a.max[i].max(b.max[i])),
    }
}

/// Whether `inner` lies in `outer`.
fn covers(outer: &Aabb, inner: &Aabb) -> bool {
    (0..3).all(|a| outer.min[a] <= inner.min[a] && inner.max[a] <= outer.max[a])
}

/// The bounds of the failing points' balls widened by `reach`.
fn failed_bbox(groups: &HashMap<[i64; 3], Vec<Failed>>, grow: f64, reach: f64) -> Aabb {
    let mut b = Aabb {
        min: [f64::INFINITY; 3],
        max: [f64::NEG_INFINITY; 3],
    };
    for &((_, p), r) in groups.values().flatten() {
        for a in 0..3 {
            let w = r * grow * (1.0 + 1e-5) + reach + 1e-9;
            b.min[a] = b.min[a].min(p[a] - w);
            b.max[a] = b.max[a].max(p[a] + w);
        }
    }
    b
}

/// The result for a source without a finite point: the core's early return.
fn all_non_finite(
    source: &dyn PointSource,
    params: &Params,
    temp: Option<TempDir>,
) -> Result<Outcome> {
    let n = source.len() as usize;
    let mut positions = Store::<Vec3>::anon(n)?;
    {
        let out = positions.as_mut_slice();
        source.for_each_chunk(&mut |start, chunk| {
            out[start as usize..start as usize + chunk.len()].copy_from_slice(chunk);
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
            ..Default::default()
        },
        positions,
        normals: Store::anon(n)?,
        labels,
        temp,
    })
}

/// Bin: every finite point to its tile, in buffers flushed as blocks.
fn bin(
    source: &dyn PointSource,
    scan: &Scan,
    plan: &Plan,
    temp: Option<&TempDir>,
    memory: u64,
) -> Result<Bins> {
    let nt = plan.tiles.len();
    let blocks = Blocks::new(temp.map(|t| t.path()), "bins", nt)?;
    // Bin buffers get an eighth of the budget, 4 KiB to 1 MiB each.
    let buf = ((memory / 8) / nt.max(1) as u64).clamp(4 << 10, 1 << 20) as usize;
    let buf = buf / RECORD * RECORD;
    let mut buffers: Vec<Vec<u8>> = vec![Vec::new(); nt];
    let mut bounds: Vec<Option<Aabb>> = vec![None; nt];
    let mut counts = vec![0u64; nt];
    let origin = scan.origin;
    source.for_each_chunk(&mut |start, chunk| {
        for (j, p) in chunk.iter().enumerate() {
            if !finite(p) {
                continue;
            }
            let l = geom::sub(*p, origin);
            let cell = scan.grid.index(scan.grid.cell_of(l));
            let t = plan.cell_tile[cell] as usize;
            let b = &mut buffers[t];
            if b.capacity() == 0 {
                b.reserve_exact(buf);
            }
            codec::put_u64(b, start + j as u64);
            for v in l {
                codec::put_f64(b, v);
            }
            counts[t] += 1;
            let bb = bounds[t].get_or_insert(Aabb { min: l, max: l });
            for a in 0..3 {
                bb.min[a] = bb.min[a].min(l[a]);
                bb.max[a] = bb.max[a].max(l[a]);
            }
            if b.len() + RECORD > buf {
                let full = std::mem::replace(b, Vec::with_capacity(buf));
                blocks.append(t, full)?;
            }
        }
        Ok(())
    })?;
    for (t, b) in buffers.into_iter().enumerate() {
        if !b.is_empty() {
            blocks.append(t, b)?;
        }
    }
    Ok(Bins {
        blocks,
        bounds,
        counts,
        // A sixteenth of the budget, at 32 bytes a decoded point.
        cache: std::sync::Mutex::new(BinCache {
            capacity: (memory / 16 / RECORD as u64) as usize,
            ..Default::default()
        }),
    })
}

/// Runs `consume` on `load(i)` for i in 0..n, loading the next item on
/// another thread while the current one is consumed: a bounded channel of
/// one item gives the back-pressure that bounds memory.
fn prefetch<T: Send>(
    n: usize,
    load: impl Fn(usize) -> Result<T> + Sync,
    mut consume: impl FnMut(usize, T) -> Result<()>,
) -> Result<()> {
    std::thread::scope(|s| {
        let (tx, rx) = crossbeam::channel::bounded::<(usize, Result<T>)>(1);
        let load = &load;
        s.spawn(move || {
            for i in 0..n {
                let item = load(i);
                let failed = item.is_err();
                if tx.send((i, item)).is_err() || failed {
                    break;
                }
            }
        });
        for (i, item) in rx {
            consume(i, item?)?;
        }
        Ok(())
    })
}

/// Sorts the interior (`..n_int`) of loaded points by Morton code: k-NN
/// queries in spatial order run about three times faster than in scan-line
/// order (DESIGN §4), and every later step reads neighbours that are near
/// in memory. (The halo is queried in the order the breadth-first search
/// meets it, which follows the interior's.) Results do not depend on the order
/// (neighbourhoods are ordered by global index on ties, labels are smallest
/// ids, bandwidth sums are exact).
fn morton_sort(ids: &mut [u64], pos: &mut [Vec3], n_int: usize) {
    let Some(bounds) = Aabb::of(pos[..n_int].iter().copied()) else {
        return;
    };
    let mut keyed: Vec<(u64, u32)> = pos[..n_int]
        .par_iter()
        .enumerate()
        .map(|(i, &p)| (crate::core::morton_code(p, &bounds), i as u32))
        .collect();
    keyed.par_sort_unstable();
    let sorted_ids: Vec<u64> = keyed.iter().map(|&(_, i)| ids[i as usize]).collect();
    let sorted_pos: Vec<Vec3> = keyed.iter().map(|&(_, i)| pos[i as usize]).collect();
    ids[..n_int].copy_from_slice(&sorted_ids);
    pos[..n_int].copy_from_slice(&sorted_pos);
}

/// A range as stored between sweeps.
#[inline]
fn pack_range(r: &Range) -> [f64; 4] {
    [r.n[0], r.n[1], r.n[2], r.h]
}

#[inline]
fn unpack_range(v: &[f64; 4]) -> Range {
    Range {
        n: [v[0], v[1], v[2]],
        h: v[3],
    }
}

/// The error when the state writer stopped (its own error is reported).
fn writer_gone() -> Error {
    Error::InvalidParameter {
        name: "out-of-core",
        what: "internal: the region state writer stopped".into(),
    }
}

/// Every interior point of a region must give its bandwidth terms: a
/// missing one would change the global bandwidth silently.
fn check_terms(terms: &BandwidthSum, r: &Region) -> Result<()> {
    if terms.count() == r.n_interior as u64 {
        return Ok(());
    }
    Err(Error::InvalidParameter {
        name: "out-of-core",
        what: format!(
            "internal: {} of {} interior points lack bandwidth terms (halo rule out of date)",
            r.n_interior as u64 - terms.count().min(r.n_interior as u64),
            r.n_interior
        ),
    })
}

/// Bandwidth sums are exact integers: order-free.
fn merge(a: BandwidthSum, b: BandwidthSum) -> BandwidthSum {
    a.merge(b)
}

impl Engine<'_> {
    fn sample_memory(&mut self) {
        let (anon, file, hwm) = rss();
        let r = &mut self.report;
        r.peak_rss_anon_bytes = r.peak_rss_anon_bytes.max(anon);
        r.peak_rss_file_bytes = r.peak_rss_file_bytes.max(file);
        r.vm_hwm_bytes = r.vm_hwm_bytes.max(hwm);
        if let Some(t) = &self.temp {
            r.temp_bytes_peak = r.temp_bytes_peak.max(t.disk_usage());
        }
    }

    /// The box `b` widened by `w`, unbounded on every side where it reaches
    /// past the cloud (no point lies there, so all points "there" are loaded).
    fn expand(&self, b: &Aabb, w: f64) -> Aabb {
        let mut out = Aabb {
            min: [0.0; 3],
            max: [0.0; 3],
        };
        for a in 0..3 {
            let lo = b.min[a] - w;
            let hi = b.max[a] + w;
            out.min[a] = if lo <= 0.0 { f64::NEG_INFINITY } else { lo };
            out.max[a] = if hi >= self.scan.local_max[a] {
                f64::INFINITY
            } else {
                hi
            };
        }
        out
    }

    /// Appends the points inside `shape` to (ids, pos), skipping bin
    /// `skip_bin`, the points of processing tile `skip_tile` and the ids in
    /// `skip`.
    fn load_shape(
        &self,
        shape: &Shape,
        skip_bin: Option<usize>,
        skip_tile: Option<usize>,
        skip: Option<&HashSet<u64>>,
        ids: &mut Vec<u64>,
        pos: &mut Vec<Vec3>,
    ) -> Result<()> {
        let b = shape.bbox();
        let g = &self.scan.grid;
        for t in 0..self.bin_plan.tiles.len() {
            if Some(t) == skip_bin {
                continue;
            }
            let Some(tb) = &self.bins.bounds[t] else {
                continue;
            };
            if !intersects(tb, &b) {
                continue;
            }
            // Bins and tiles are boxes of grid cells: whole bins settle
            // the tile test, and a bin inside a box shape the shape test.
            let bin_cells = &self.bin_plan.tiles[t];
            let tile_test = match skip_tile {
                Some(st) => match cell_relation(bin_cells, &self.plan.tiles[st]) {
                    CellRelation::Inside => continue,
                    CellRelation::Apart => None,
                    CellRelation::Partly => Some(st),
                },
                None => None,
            };
            let all_hold = matches!(shape, Shape::Box(sb) if covers(sb, tb));
            let d = self.bins.read(t)?;
            for (&id, &p) in d.0.iter().zip(&d.1) {
                if (all_hold || shape.holds(&p))
                    && !skip.is_some_and(|s| s.contains(&id))
                    && tile_test
                        .is_none_or(|st| self.plan.cell_tile[g.index(g.cell_of(p))] as usize != st)
                {
                    ids.push(id);
                    pos.push(p);
                }
            }
        }
        Ok(())
    }

    /// The interior points of processing tile `t`: those of the bins it
    /// overlaps whose cell is the tile's.
    fn read_tile(&self, t: usize) -> Result<(Vec<u64>, Vec<Vec3>)> {
        let tile = &self.plan.tiles[t];
        let g = &self.scan.grid;
        let (mut ids, mut pos) = (Vec::new(), Vec::new());
        for (b, bt) in self.bin_plan.tiles.iter().enumerate() {
            if !(0..3).all(|a| bt.lo[a] < tile.hi[a] && tile.lo[a] < bt.hi[a]) {
                continue;
            }
            let d = self.bins.read(b)?;
            if let CellRelation::Inside = cell_relation(bt, tile) {
                ids.extend_from_slice(&d.0);
                pos.extend_from_slice(&d.1);
                continue;
            }
            for (&id, &p) in d.0.iter().zip(&d.1) {
                if self.plan.cell_tile[g.index(g.cell_of(p))] as usize == t {
                    ids.push(id);
                    pos.push(p);
                }
            }
        }
        Ok((ids, pos))
    }

    /// Estimated k-NN radius in processing tile `t`.
    fn radius_estimate(&self, t: usize, k: usize) -> f64 {
        self.radius_for(self.tile_spacing[t], k)
    }

    /// Estimated k-NN radius at a spacing.
    fn radius_for(&self, spacing: f64, k: usize) -> f64 {
        let r = spacing * (k.max(1) as f64 / std::f64::consts::PI).sqrt();
        r.max(self.scan.grid.cell * 1e-6).max(f64::MIN_POSITIVE)
    }

    fn k_eff(&self, k: usize) -> usize {
        k.min(self.scan.finite.saturating_sub(1) as usize)
    }

    /// The noise estimate of [`noise::estimate`], over tiles: each sample
    /// point's terms from a region where its k0-neighbourhood is complete.
    fn noise_estimate(&mut self) -> Result<NoiseEstimate> {
        let stride = noise::sample_stride(self.report.points);
        let n_finite = self.scan.finite as usize;
        let mut k = noise::START_K;
        loop {
            self.report.noise_sweeps += 1;
            let kk = self.k_eff(k);
            let mut sig = Vec::new();
            let mut sp = Vec::new();
            let nt = self.bin_plan.tiles.len();
            let this = &*self;
            prefetch(
                nt,
                |t| {
                    let d = this.bins.read(t)?;
                    let (ids, pos) = (d.0.clone(), d.1.clone());
                    let samples: Vec<(u64, Vec3)> = ids
                        .iter()
                        .zip(&pos)
                        .filter(|(&id, _)| id % stride == 0)
                        .map(|(&id, &p)| (id, p))
                        .collect();
                    if samples.is_empty() {
                        return Ok((samples, Vec::new(), Vec::new(), None));
                    }
                    let w = 2.0 * this.radius_for(this.bin_spacing[t], kk);
                    let shape = Shape::Box(this.expand(&this.bins.bounds[t].expect("points"), w));
                    let (mut li, mut lp) = (ids, pos);
                    this.load_shape(&shape, Some(t), None, None, &mut li, &mut lp)?;
                    Ok((samples, li, lp, Some(shape)))
                },
                |_, (samples, li, lp, shape)| {
                    let Some(shape) = shape else { return Ok(()) };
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
                        if graph.k == kk && shape.contains_ball(lp[i as usize], graph.radius2[row])
                        {
                            let (s, d) = noise::sample_terms(&lp, &graph, row, i as usize);
                            sig.push(s);
                            sp.push(d);
                        } else {
                            let r = if graph.k == kk {
                                graph.radius2[row].sqrt()
                            } else {
                                0.0
                            };
                            failed.push((samples[row], r));
                        }
                    }
                    drop(index);
                    drop(lp);
                    // Each failed sample alone, in a ball around it: an
                    // outlier's ball crosses little of the surface.
                    for (item, r) in failed {
                        let mut radius =
                            (r * (1.0 + 1e-6)).max(2.0 * this.radius_for(this.bin_spacing[0], kk));
                        loop {
                            let shape = Shape::Ball(item.1, radius);
                            let (mut li, mut lp) = (vec![item.0], vec![item.1]);
                            let skip: HashSet<u64> = [item.0].into_iter().collect();
                            this.load_shape(&shape, None, None, Some(&skip), &mut li, &mut lp)?;
                            let graph = NeighborIndex::new(&lp, &li).graph_of(&[0], kk);
                            if graph.k == kk && shape.contains_ball(lp[0], graph.radius2[0]) {
                                let (s, d) = noise::sample_terms(&lp, &graph, 0, 0);
                                sig.push(s);
                                sp.push(d);
                                break;
                            }
                            radius = (2.0 * radius).max(this.diagonal() * 1e-9);
                        }
                    }
                    Ok(())
                },
            )?;
            let samples = sig.len();
            let e = NoiseEstimate {
                sigma: noise::median(&mut sig),
                spacing: noise::median(&mut sp),
                k: kk,
                samples,
            };
            match noise::next_k(&e) {
                Some(bigger) if bigger < n_finite => k = bigger,
                _ => return Ok(e),
            }
        }
    }

    /// [`crate::core::resolve`] over tiles.
    fn resolve(&mut self) -> Result<Settings> {
        let p = self.params;
        let needs_estimate =
            p.k.is_none() || p.iterations.is_none() || p.clustering == Clustering::Octree;
        let noise = if needs_estimate && self.scan.finite > 1 {
            Some(self.noise_estimate()?)
        } else {
            None
        };
        let (k_auto, it_auto) = noise
            .as_ref()
            .map_or((12, 1), noise::choose_k_and_iterations);
        let spacing = noise.as_ref().map_or(1.0, |e| e.spacing);
        let mut s = Settings::explicit(
            p.clone(),
            p.k.unwrap_or(k_auto),
            p.iterations.unwrap_or(it_auto),
            spacing,
        );
        s.noise = noise;
        Ok(s)
    }

    /// The diagonal of the cloud's bounds.
    fn diagonal(&self) -> f64 {
        geom::norm(self.scan.local_max).max(f64::MIN_POSITIVE)
    }

    /// A region over the loaded points (`li`, `lp`; the first `n_int` are
    /// the interior) that are complete within `shape`: the k-NN rows of the
    /// points within [`HOPS`] hops of the interior, found breadth first;
    /// points one hop further are kept as inputs with rows marked
    /// incomplete, the rest of the loaded points are dropped. Returns the
    /// state (interior first, passing interior points only) and the interior
    /// points that failed, with their k-NN radius here (an upper bound of
    /// their true one).
    fn region_from(
        &self,
        li: &[u64],
        lp: &[Vec3],
        n_int: usize,
        shape: &Shape,
        k_eff: usize,
        cap: f64,
    ) -> (Option<RegionState>, Vec<Failed>, Option<Aabb>) {
        let tq = Instant::now();
        let index = NeighborIndex::new(lp, li);
        let t_tree = tq.elapsed().as_secs_f64();
        let n = lp.len();
        // Position of each loaded point in the region (u32::MAX: not in it).
        let mut slot = vec![u32::MAX; n];
        let mut members: Vec<u32> = (0..n_int as u32).collect();
        for (i, s) in slot.iter_mut().enumerate().take(n_int) {
            *s = i as u32;
        }
        let mut rows: Vec<u32> = Vec::new(); // neighbour rows, by member
        let mut radius2: Vec<f64> = Vec::new();
        let mut exact: Vec<bool> = Vec::new();
        let mut k_got = k_eff;
        let mut level_start = 0usize;
        for _level in 0..=HOPS {
            let queries: Vec<u32> = members[level_start..].to_vec();
            level_start = members.len();
            if queries.is_empty() {
                break;
            }
            let g = index.graph_of(&queries, k_eff);
            k_got = g.k;
            for (row, &q) in queries.iter().enumerate() {
                let r2 = g.radius2[row];
                let ok = g.k == k_eff && shape.contains_ball(lp[q as usize], r2);
                exact.push(ok);
                radius2.push(r2);
                for &j in g.of(row) {
                    if slot[j as usize] == u32::MAX {
                        slot[j as usize] = members.len() as u32;
                        members.push(j);
                    }
                    rows.push(j);
                }
            }
        }
        drop(index);
        let t_q = tq.elapsed().as_secs_f64();
        let k = k_got;
        let queried = exact.len();
        // The outer ring: inputs only.
        for m in queried..members.len() {
            exact.push(false);
            radius2.push(f64::INFINITY);
            rows.extend(std::iter::repeat_n(members[m], k));
        }
        let mut need = exact.clone();
        let graph_local = |rows: &[u32]| KnnGraph {
            k,
            neighbors: rows.iter().map(|&j| slot[j as usize]).collect(),
            radius2: Vec::new(),
        };
        let hop_graph = graph_local(&rows);
        for _ in 0..HOPS {
            need = hop(&need, &hop_graph);
        }
        // What the failing points lack: the k-NN balls of the incomplete
        // rows within HOPS hops of them (radii here bound the true ones).
        let mut lacking: Option<Aabb> = None;
        let mut unknown = false;
        {
            let mut level = vec![u8::MAX; members.len()];
            let mut frontier: Vec<usize> = (0..n_int).filter(|&i| !need[i]).collect();
            for &i in &frontier {
                level[i] = 0;
            }
            for l in 0..=HOPS {
                let mut next = Vec::new();
                for &m in &frontier {
                    if !exact[m] {
                        if k != k_eff || !radius2[m].is_finite() {
                            unknown = true;
                        } else {
                            // The radius here is only an upper bound, loose
                            // for rows that saw few points: grow by at most
                            // `cap` per round.
                            let r = radius2[m].sqrt().min(cap) * (1.0 + 4.0 * RADIUS_SLACK) + 1e-9;
                            let p = lp[members[m] as usize];
                            let b = Aabb {
                                min: p.map(|v| v - r),
                                max: p.map(|v| v + r),
                            };
                            lacking = Some(match lacking {
                                None => b,
                                Some(a) => Aabb {
                                    min: [0, 1, 2].map(|i| a.min[i].min(b.min[i])),
                                    max: [0, 1, 2].map(|i| a.max[i].max(b.max[i])),
                                },
                            });
                        }
                    }
                    if l < HOPS {
                        for &j in hop_graph.of(m) {
                            if level[j as usize] == u8::MAX {
                                level[j as usize] = (l + 1) as u8;
                                next.push(j as usize);
                            }
                        }
                    }
                }
                frontier = next;
            }
        }
        let lacking = if unknown { None } else { lacking };
        let failed: Vec<Failed> = (0..n_int)
            .filter(|&i| !need[i])
            .map(|i| {
                let r = if k == k_eff && radius2[i].is_finite() {
                    radius2[i].sqrt()
                } else {
                    0.0
                };
                ((li[i], lp[i]), r)
            })
            .collect();
        let passed = n_int - failed.len();
        if debug() && n_int > 10000 {
            eprintln!(
                "region_from n={n} tree {t_tree:.3} queries {t_q:.3} total {:.3}",
                tq.elapsed().as_secs_f64()
            );
        }
        if passed == 0 {
            return (None, failed, lacking);
        }
        // Rows the region may not trust get an infinite radius: the core
        // then marks them incomplete (its loaded box is unbounded here).
        let radius2: Vec<f64> = radius2
            .iter()
            .zip(&exact)
            .map(|(&r, &ok)| if ok { r } else { f64::INFINITY })
            .collect();
        let graph = KnnGraph {
            k,
            neighbors: hop_graph.neighbors,
            radius2,
        };
        let ids: Vec<u64> = members.iter().map(|&m| li[m as usize]).collect();
        let pos: Vec<Vec3> = members.iter().map(|&m| lp[m as usize]).collect();
        let state = if failed.is_empty() {
            RegionState {
                ids,
                pos0: pos,
                n_interior: n_int,
                graph,
            }
        } else {
            let mut order: Vec<u32> = (0..n_int as u32).filter(|&i| need[i as usize]).collect();
            order.extend((0..n_int as u32).filter(|&i| !need[i as usize]));
            order.extend(n_int as u32..members.len() as u32);
            permute(ids, pos, graph, &order, passed)
        };
        (Some(state), failed, lacking)
    }

    /// The exact k-NN of a point from the loaded points inside the ball of
    /// radius `r` (an upper bound of its k-NN radius) around it: the ball
    /// as a shape and the box of the neighbours, or `None` if the ball did
    /// not hold them.
    fn true_neighbours(
        &self,
        id: u64,
        p: Vec3,
        r: f64,
        k_eff: usize,
        src: &GriddedPoints,
    ) -> Option<(Shape, Aabb)> {
        let ball = Shape::Ball(p, r * (1.0 + 4.0 * RADIUS_SLACK) + 1e-9);
        let (mut li, mut lp) = (vec![id], vec![p]);
        for j in src.grid.gather(&src.pos, &ball) {
            let q = src.ids[j as usize];
            if q != id {
                li.push(q);
                lp.push(src.pos[j as usize]);
            }
        }
        let g = NeighborIndex::new(&lp, &li).graph_of(&[0], k_eff);
        if g.k != k_eff || !ball.contains_ball(p, g.radius2[0]) {
            return None;
        }
        let nb = Aabb::of(g.of(0).iter().map(|&j| lp[j as usize]).chain([p]))?;
        Some((ball, nb))
    }

    /// Builds the regions of tile `t` (the tile, then fallback regions for
    /// what it could not finish), calling `done` on each.
    fn build_tile(
        &self,
        t: usize,
        li: Vec<u64>,
        lp: Vec<Vec3>,
        n_int: usize,
        shape: Shape,
        k: usize,
        stats: &mut (u64, usize, u64),
        done: &mut dyn FnMut(RegionState) -> Result<()>,
    ) -> Result<()> {
        let k_eff = self.k_eff(k);
        let (state, failed, _) = self.region_from(&li, &lp, n_int, &shape, k_eff, f64::INFINITY);
        if let Some(st) = state {
            stats.2 += st.ids.len() as u64;
            done(st)?;
        }
        if failed.is_empty() {
            return Ok(());
        }
        stats.0 += failed.len() as u64;
        // The tile's loaded points serve every fallback load inside its box
        // without reading the bins again.
        let tile_box = match &shape {
            Shape::Box(b) => Some(*b),
            _ => None,
        };
        let widen = |b: Aabb, w: f64| Aabb {
            min: b.min.map(|v| v - w),
            max: b.max.map(|v| v + w),
        };
        let reach = HOPS as f64 * 1.25 * self.radius_estimate(t, k_eff);
        let cell = reach.max(self.diagonal() * 1e-9);
        // The points inside box `b`, with a grid: the tile's, or read from
        // the bins where the box reaches past the tile's.
        let fetch = |b: &Aabb| -> Result<GriddedPoints> {
            let (mut ui, mut up) = (Vec::new(), Vec::new());
            match tile_box {
                Some(tb) if covers(&tb, b) => {
                    for (id, p) in li.iter().zip(&lp) {
                        if (0..3).all(|a| p[a] >= b.min[a] && p[a] <= b.max[a]) {
                            ui.push(*id);
                            up.push(*p);
                        }
                    }
                }
                _ => self.load_shape(&Shape::Box(*b), None, None, None, &mut ui, &mut up)?,
            }
            Ok(GriddedPoints::new(ui, up, cell))
        };
        // What the fallback rounds read, kept: a round whose shapes lie in
        // what the previous one read reads nothing again (the first round
        // reads what the ball search read). Fetch time and count go to the
        // debug output.
        let fetched = std::cell::Cell::new((0usize, 0.0f64));
        let mut held: Option<(Aabb, GriddedPoints)> = None;
        let timed_fetch = |b: &Aabb| -> Result<GriddedPoints> {
            let t0 = Instant::now();
            let got = fetch(b)?;
            let (n, s) = fetched.get();
            fetched.set((n + 1, s + t0.elapsed().as_secs_f64()));
            Ok(got)
        };
        // The rest, grouped by cubes a few reaches wide (an isolated outlier
        // gets its own group), each in a region made of its points' own
        // k-NN balls and a box around their true neighbours; a group that
        // still fails grows by exactly the balls its incomplete rows lack.
        let cube = 4.0 * reach.max(self.diagonal() * 1e-9);
        let mut groups: HashMap<[i64; 3], Vec<Failed>> = HashMap::new();
        for f in failed {
            let key = f.0 .1.map(|v| (v / cube).floor() as i64);
            groups.entry(key).or_default().push(f);
        }
        let union = failed_bbox(&groups, 1.0, reach);
        let mut keyed: Vec<([i64; 3], Vec<Failed>)> = groups.drain().collect();
        keyed.sort_unstable_by_key(|(key, _)| *key);
        let src = points_covering(&mut held, &union, timed_fetch)?;
        // Groups are independent: each is built on its own, in parallel;
        // their regions are handed on in group order.
        let mut pending: Vec<(Vec<Failed>, Shape)> = keyed
            .into_par_iter()
            .map(|(_, group)| {
                let mut parts = Vec::new();
                let mut near: Option<Aabb> = None;
                for &((id, p), r) in &group {
                    let b = match (r > 0.0)
                        .then(|| self.true_neighbours(id, p, r, k_eff, src))
                        .flatten()
                    {
                        Some((ball, nb)) => {
                            parts.push(ball);
                            widen(nb, reach)
                        }
                        None => widen(Aabb { min: p, max: p }, r + reach),
                    };
                    near = Some(near.map_or(b, |a| bbox_union(&a, &b)));
                }
                if let Some(b) = near {
                    // Balls inside the box add nothing.
                    parts.retain(|s| !covers(&b, &s.bbox()));
                    parts.push(Shape::Box(b));
                }
                (group, Shape::Union(parts))
            })
            .collect();
        let mut round: i32 = 0;
        while !pending.is_empty() {
            // Every point of every shape must be in what was read.
            let all = pending
                .iter()
                .map(|(_, s)| s.bbox())
                .reduce(|a, b| bbox_union(&a, &b))
                .expect("non-empty");
            let src = points_covering(&mut held, &all, timed_fetch)?;
            let cap = reach * 2f64.powi(round);
            let built: Vec<_> = pending
                .into_par_iter()
                .map(|(group, shape)| {
                    let mut li: Vec<u64> = group.iter().map(|f| f.0 .0).collect();
                    let mut lp: Vec<Vec3> = group.iter().map(|f| f.0 .1).collect();
                    let skip: HashSet<u64> = li.iter().copied().collect();
                    for j in src.grid.gather(&src.pos, &shape) {
                        let id = src.ids[j as usize];
                        if !skip.contains(&id) {
                            li.push(id);
                            lp.push(src.pos[j as usize]);
                        }
                    }
                    let n = group.len();
                    let (state, again, lacking) = self.region_from(&li, &lp, n, &shape, k_eff, cap);
                    (group, shape, li.len(), state, again, lacking)
                })
                .collect();
            let mut next = Vec::new();
            for (group, shape, n_loaded, state, again, lacking) in built {
                stats.1 += 1;
                if debug() {
                    let bb = shape.bbox();
                    eprintln!(
                        "fallback t={t} round={round} group={} loaded={n_loaded} kept={} failed={} extent={:?} r={:?}",
                        group.len(),
                        state.as_ref().map_or(0, |s| s.ids.len()),
                        again.len(),
                        [0, 1, 2].map(|a| (bb.max[a] - bb.min[a]).round()),
                        group.iter().map(|f| f.1.round()).take(3).collect::<Vec<_>>()
                    );
                }
                if let Some(st) = state {
                    stats.2 += st.ids.len() as u64;
                    done(st)?;
                }
                if again.is_empty() {
                    continue;
                }
                let b = shape.bbox();
                let grown = match lacking {
                    Some(l) => Shape::Union(vec![shape, Shape::Box(l)]),
                    // No radius to go by (too few points): twice as wide.
                    None => {
                        let w = [0, 1, 2]
                            .map(|a| b.max[a] - b.min[a])
                            .into_iter()
                            .fold(self.diagonal() * 1e-9, f64::max);
                        Shape::Box(widen(b, w))
                    }
                };
                next.push((again, grown));
            }
            pending = next;
            round += 1;
            if round > 64 {
                return Err(Error::InvalidParameter {
                    name: "out-of-core",
                    what: format!("internal: tile {t}: fallback regions do not converge"),
                });
            }
        }
        if debug() {
            let (n, s) = fetched.get();
            eprintln!("tile {t}: fallback rounds {round}, reads {n} ({s:.3}s)");
        }
        Ok(())
    }

    fn run(mut self, source: &dyn PointSource, progress: &dyn Progress) -> Result<Outcome> {
        let n = self.report.points as usize;
        let t = Instant::now();
        let settings = self.resolve()?;
        self.report.seconds_noise = t.elapsed().as_secs_f64();
        self.sample_memory();
        // The processing tiles, for the k now known.
        if self.options.tile_points.is_none() {
            let target = tile_points_for(self.options.memory, self.k_eff(settings.k).max(1));
            self.plan = Plan::new(&self.scan.grid, target);
            self.tile_spacing = spacing_guesses(&self.scan, &self.plan);
        }
        self.report.tile_target = self.plan.target;
        self.report.tiles = self.plan.tiles.len();
        self.report.bins = self.bin_plan.tiles.len();
        self.report.plan = self
            .plan
            .tiles
            .iter()
            .map(|t| (t.lo, t.hi, t.points))
            .collect();
        // Calibrate the grid's spacing guesses by the measured median spacing.
        if let Some(e) = &settings.noise {
            let mut guesses: Vec<f64> = self.tile_spacing.clone();
            let g = noise::median(&mut guesses);
            if g > 0.0 && e.spacing > 0.0 {
                let c = (e.spacing / g).clamp(0.25, 4.0);
                for s in &mut self.tile_spacing {
                    *s *= c;
                }
            }
        }

        let dir = self.temp.as_ref().map(|t| t.path().to_path_buf());
        let file_backed = dir.is_some();
        let new_store = |name: &str| -> Result<Store<Vec3>> {
            match &dir {
                Some(d) => Store::file(&d.join(name), n),
                None => Store::anon(n),
            }
        };
        let mut cur = new_store("positions-a")?;
        let mut next = new_store("positions-b")?;
        let mut normals = new_store("normals")?;
        let iterations = settings.iterations;
        let with_labels = settings.params.method == Method::MeanShift
            && iterations > 0
            && settings.params.segment_labels;
        let mut labels = if with_labels {
            Some(match &dir {
                Some(d) => Store::<u64>::file(&d.join("labels"), n)?,
                None => Store::<u64>::anon(n)?,
            })
        } else {
            None
        };
        // The ranges of the current positions, written by each point's own
        // region (where its neighbourhood is complete) at the end of a
        // sweep, read by every region holding the point in the next: step 1
        // is computed once per pass, as in memory, not again at the start
        // of each sweep.
        let range_store = |name: &str| -> Result<Store<[f64; 4]>> {
            match &dir {
                Some(d) => Store::file(&d.join(name), n),
                None => Store::anon(n),
            }
        };
        let mut ranges_cur = if iterations > 0 {
            range_store("ranges-a")?
        } else {
            Store::anon(0)?
        };
        let mut ranges_next = if iterations > 1 {
            range_store("ranges-b")?
        } else {
            Store::anon(0)?
        };
        // Region states are written once and read every sweep, on the critical
        // path: zstd's fast negative level.
        let mut states = Blocks::new(dir.as_deref(), "regions", 0)?.with_level(-3);

        // Regions, and sweep 0: the first pass's bandwidth terms.
        let t = Instant::now();
        progress.begin("regions", self.scan.finite);
        let mut stats = (0u64, 0usize, 0u64);
        let mut sum = BandwidthSum::default();
        {
            let this = &self;
            let cur_s = cur.as_mut_slice();
            let ranges_s = ranges_cur.as_mut_slice();
            let normals_s = normals.as_mut_slice();
            let states = &mut states;
            let stats = &mut stats;
            let sum = &mut sum;
            // States are encoded, compressed and written by their own
            // thread, beside the next region's k-NN work; a bounded channel
            // of one keeps at most two copies in memory.
            std::thread::scope(|s| -> Result<()> {
                let (tx, rx) = crossbeam::channel::bounded::<RegionState>(1);
                let writer = s.spawn(move || -> Result<()> {
                    for st in rx {
                        let key = states.add_key();
                        states.append(key, st.encode())?;
                    }
                    Ok(())
                });
                // The loader thread reads a tile and builds its regions (the
                // k-NN work, fallbacks included) while this one finishes the
                // previous tile's: their serial parts overlap each other's
                // parallel ones.
                let built = prefetch(
                    this.plan.tiles.len(),
                    |t| {
                        let t0 = Instant::now();
                        let (mut li, mut lp) = this.read_tile(t)?;
                        let n_int = li.len();
                        let mut built = Vec::new();
                        let mut tile_stats = (0u64, 0usize, 0u64);
                        let Some(bounds) = Aabb::of(lp.iter().copied()) else {
                            return Ok((built, tile_stats));
                        };
                        // Twice and a half the estimated reach: the estimate
                        // assumes an even surface density, and walls and
                        // vegetation have larger k-NN radii. Measured on the
                        // synthetic scenes at 1 M points: at 1.25x, 16 %
                        // halo and 675 points in 41 fallback regions; at
                        // 2.5x, 10 % and 3 points in 5 (the kept halo is
                        // bounded by the hops, not by the box, from there on).
                        let w = (HOPS + 1) as f64
                            * 2.5
                            * this.radius_estimate(t, this.k_eff(settings.k));
                        let shape = Shape::Box(this.expand(&bounds, w));
                        this.load_shape(&shape, None, Some(t), None, &mut li, &mut lp)?;
                        morton_sort(&mut li, &mut lp, n_int);
                        let t_load = t0.elapsed().as_secs_f64();
                        this.build_tile(
                            t,
                            li,
                            lp,
                            n_int,
                            shape,
                            settings.k,
                            &mut tile_stats,
                            &mut |st| {
                                built.push(st);
                                Ok(())
                            },
                        )?;
                        if debug() {
                            eprintln!(
                                "tile {t}: build {:.3}s (load {t_load:.3}s)",
                                t0.elapsed().as_secs_f64()
                            );
                        }
                        Ok((built, tile_stats))
                    },
                    |_, (built, tile_stats)| {
                        stats.0 += tile_stats.0;
                        stats.1 += tile_stats.1;
                        stats.2 += tile_stats.2;
                        for mut st in built {
                            let pos0 = std::mem::take(&mut st.pos0);
                            for i in 0..st.n_interior {
                                cur_s[st.ids[i] as usize] = pos0[i];
                            }
                            if iterations == 0 {
                                let ranges = range::estimate(&pos0, &st.graph);
                                for i in 0..st.n_interior {
                                    normals_s[st.ids[i] as usize] = ranges[i].n;
                                }
                            }
                            progress.advance(st.n_interior as u64);
                            if iterations == 0 {
                                tx.send(st).map_err(|_| writer_gone())?;
                                continue;
                            }
                            let copy = RegionState {
                                ids: st.ids.clone(),
                                pos0: Vec::new(),
                                n_interior: st.n_interior,
                                graph: st.graph.clone(),
                            };
                            tx.send(copy).map_err(|_| writer_gone())?;
                            let mut r = st.into_region(pos0);
                            r.estimate_range();
                            let terms = r.bandwidth_terms();
                            check_terms(&terms, &r)?;
                            *sum = merge(*sum, terms);
                            let rs = r.ranges();
                            for i in 0..r.n_interior {
                                ranges_s[r.ids[i] as usize] = pack_range(&rs[i]);
                            }
                        }
                        Ok(())
                    },
                );
                drop(tx);
                // The writer's own error (a full disk) explains a closed channel.
                let written = writer.join().unwrap_or_else(|_| Err(writer_gone()));
                written.and(built)
            })?;
        }
        progress.end("regions");
        self.bins.forget();
        self.report.reprocessed_points = stats.0;
        self.report.fallback_regions = stats.1;
        self.report.loaded_points = stats.2;
        self.report.regions = states.keys();
        self.report.halo_overhead = stats.2 as f64 / self.scan.finite.max(1) as f64 - 1.0;
        self.report.seconds_regions = t.elapsed().as_secs_f64();
        self.sample_memory();

        // Sweeps 1..=P: pass p-1 with its bandwidth, then the next pass's terms.
        let pairs = Blocks::new(dir.as_deref(), "pairs", 1)?;
        for pass in 0..iterations {
            let t = Instant::now();
            let last = pass + 1 == iterations;
            let bw = settings.bandwidth(sum.bandwidth(settings.k));
            self.report.bandwidths.push(bw);
            progress.begin(
                &format!("pass {}/{}", pass + 1, iterations),
                self.scan.finite,
            );
            let mut next_sum = BandwidthSum::default();
            {
                let cur_s = cur.as_slice();
                let next_s = next.as_mut_slice();
                let ranges_s = ranges_cur.as_slice();
                let ranges_next_s = ranges_next.as_mut_slice();
                let normals_s = normals.as_mut_slice();
                let mut labels_s = labels.as_mut().map(|l| l.as_mut_slice());
                let states = &states;
                let mut pair_buf: Vec<u8> = Vec::new();
                prefetch(
                    states.keys(),
                    |i| {
                        let blocks = states.read(i)?;
                        let block = blocks.first().ok_or_else(|| Error::InvalidParameter {
                            name: "tmp-dir",
                            what: "a region state is missing from the temp directory".into(),
                        })?;
                        RegionState::decode(block)
                    },
                    |_, mut st| {
                        if !last {
                            // Every result this sweep keeps (interior
                            // positions, ranges and bandwidth terms) reads
                            // only rows the region was built to trust
                            // (HOPS hops around the interior); the other
                            // rows only feed halo results, which are
                            // dropped. Trusting them all lets the core skip
                            // its completeness hops. The last sweep keeps
                            // them: halo labels must come from complete
                            // rows only.
                            st.graph.radius2.iter_mut().for_each(|r| *r = 0.0);
                        }
                        let positions = st.ids.iter().map(|&id| cur_s[id as usize]).collect();
                        let n_interior = st.n_interior;
                        let ranges = st
                            .ids
                            .iter()
                            .map(|&id| unpack_range(&ranges_s[id as usize]))
                            .collect();
                        let mut r = st.into_region(positions);
                        r.set_ranges(ranges);
                        r.filter_pass(&settings, bw, last);
                        let complete = r.complete();
                        if let Some(i) = (0..n_interior).find(|&i| !complete[i]) {
                            return Err(Error::InvalidParameter {
                                name: "out-of-core",
                                what: format!(
                                    "internal: point {} incomplete in its region (halo rule out of date)",
                                    r.ids[i]
                                ),
                            });
                        }
                        for i in 0..n_interior {
                            next_s[r.ids[i] as usize] = r.positions[i];
                        }
                        if last {
                            for i in 0..n_interior {
                                normals_s[r.ids[i] as usize] = r.normals[i];
                            }
                            if let (Some(ls), Some(rl)) = (labels_s.as_mut(), r.labels.as_ref()) {
                                for i in 0..n_interior {
                                    ls[r.ids[i] as usize] = rl[i];
                                }
                                for i in n_interior..r.ids.len() {
                                    {
                                        codec::put_u64(&mut pair_buf, r.ids[i]);
                                        codec::put_u64(&mut pair_buf, rl[i]);
                                    }
                                }
                                if pair_buf.len() >= 1 << 20 {
                                    pairs.append(0, std::mem::take(&mut pair_buf))?;
                                }
                            }
                        } else {
                            r.estimate_range();
                            let terms = r.bandwidth_terms();
                            check_terms(&terms, &r)?;
                            next_sum = merge(next_sum, terms);
                            let rs = r.ranges();
                            for i in 0..n_interior {
                                ranges_next_s[r.ids[i] as usize] = pack_range(&rs[i]);
                            }
                        }
                        progress.advance(n_interior as u64);
                        Ok(())
                    },
                )?;
                if !pair_buf.is_empty() {
                    pairs.append(0, pair_buf)?;
                }
            }
            progress.end("pass");
            std::mem::swap(&mut cur, &mut next);
            std::mem::swap(&mut ranges_cur, &mut ranges_next);
            ranges_cur.release(file_backed);
            ranges_next.release(file_backed);
            cur.release(file_backed);
            next.release(file_backed);
            sum = next_sum;
            self.report.seconds_sweeps.push(t.elapsed().as_secs_f64());
            self.sample_memory();
        }
        drop(states);
        drop(next);

        // Labels: union of region labels over shared points, smallest root.
        let t = Instant::now();
        if let Some(ls) = labels.as_mut() {
            let ls = ls.as_mut_slice();
            let mut parent: HashMap<u64, u64> = HashMap::new();
            fn find(parent: &mut HashMap<u64, u64>, mut a: u64) -> u64 {
                let mut path = Vec::new();
                while let Some(&p) = parent.get(&a) {
                    if p == a {
                        break;
                    }
                    path.push(a);
                    a = p;
                }
                for x in path {
                    parent.insert(x, a);
                }
                a
            }
            pairs.for_each_block(0, |block| {
                let mut r = codec::Reader::new(block);
                while !r.done() {
                    let id = r.u64();
                    let here = r.u64();
                    let owner = ls[id as usize];
                    let (a, b) = (find(&mut parent, here), find(&mut parent, owner));
                    if a != b {
                        let (lo, hi) = if a < b { (a, b) } else { (b, a) };
                        parent.insert(hi, lo);
                    }
                }
                Ok(())
            })?;
            pairs.clear(0)?;
            if !parent.is_empty() {
                // Flatten once so the per-point lookups are single steps.
                let keys: Vec<u64> = parent.keys().copied().collect();
                for key in keys {
                    find(&mut parent, key);
                }
                ls.par_iter_mut().for_each(|l| {
                    if let Some(&p) = parent.get(l) {
                        *l = p;
                    }
                });
            }
        }
        self.report.seconds_labels = t.elapsed().as_secs_f64();

        // Finalize: global coordinates; non-finite points as they were.
        let t = Instant::now();
        {
            let origin = self.scan.origin;
            let pos = cur.as_mut_slice();
            let mut ls = labels.as_mut().map(|l| l.as_mut_slice());
            source.for_each_chunk(&mut |start, chunk| {
                let s = start as usize;
                for (j, p) in chunk.iter().enumerate() {
                    if finite(p) {
                        pos[s + j] = geom::add(pos[s + j], origin);
                    } else {
                        pos[s + j] = *p;
                        if let Some(l) = ls.as_mut() {
                            l[s + j] = u64::MAX;
                        }
                    }
                }
                Ok(())
            })?;
        }
        self.report.seconds_finalize = t.elapsed().as_secs_f64();
        self.sample_memory();
        let _ = self.options;
        Ok(Outcome {
            settings,
            report: self.report,
            positions: cur,
            normals,
            labels,
            temp: self.temp,
        })
    }
}

/// A region state from loaded points and their graph, in the local order
/// `order` (new → old); the first `n_interior` of the new order are interior.
fn permute(
    ids: Vec<u64>,
    pos: Vec<Vec3>,
    graph: KnnGraph,
    order: &[u32],
    n_interior: usize,
) -> RegionState {
    let n = order.len();
    let mut inv = vec![0u32; n];
    for (new, &old) in order.iter().enumerate() {
        inv[old as usize] = new as u32;
    }
    let k = graph.k;
    let mut neighbors = vec![0u32; n * k];
    if k > 0 {
        neighbors
            .par_chunks_mut(k)
            .zip(order.par_iter())
            .for_each(|(row, &old)| {
                for (x, &j) in row.iter_mut().zip(graph.of(old as usize)) {
                    *x = inv[j as usize];
                }
            });
    }
    let radius2 = order.iter().map(|&o| graph.radius2[o as usize]).collect();
    RegionState {
        ids: order.iter().map(|&o| ids[o as usize]).collect(),
        pos0: order.iter().map(|&o| pos[o as usize]).collect(),
        n_interior,
        graph: KnnGraph {
            k,
            neighbors,
            radius2,
        },
    }
}
