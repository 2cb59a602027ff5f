//! LAS in, LAS out through the tiled engine: positions read from the map
//! equal the `las` crate's; the output is the input byte for byte except
//! X, Y, Z and the header bounds; X, Y, Z are those of the in-memory path
//! (the tiled engine's exactness, docs/out-of-core.md).

use crate::common;

use las::point::{Classification, Format as PointFormat};
use las::{Builder, Point, Writer};
use msdenoise::core::{self, Params, Silent};
use msdenoise::io::{self, ExtraFields};
use msdenoise::ooc::{self, las::LasMap, Options, PointSource};
use std::path::Path;

/// A LAS 1.4 point format 6 file of a noisy terrain-like surface at UTM
/// coordinates, with a VLR, two EVLRs and 4 extra bytes per record.
fn make_las(path: &Path, n: usize) {
    let mut b = Builder::from((1, 4));
    b.point_format = PointFormat::new(6).unwrap();
    b.point_format.extra_bytes = 4;
    b.transforms = common::las_transforms([0.001; 3], 500_000.0, 4_000_000.0);
    b.vlrs.push(common::test_vlr());
    b.evlrs = common::test_evlrs();
    let mut w = Writer::from_path(path, b.into_header().unwrap()).unwrap();
    let mut rng = common::Rng::new(12);
    for i in 0..n {
        let (u, v) = (rng.uniform() * 100.0, rng.uniform() * 100.0);
        let roof = if (30.0..60.0).contains(&u) && (20.0..50.0).contains(&v) {
            8.0
        } else {
            0.0
        };
        w.write_point(Point {
            x: 500_100.0 + u,
            y: 4_000_200.0 + v,
            z: 120.0 + 0.02 * u + roof + 0.05 * rng.gauss(),
            intensity: (i % 4000) as u16,
            return_number: 1 + (i % 2) as u8,
            number_of_returns: 2,
            classification: Classification::new(if roof > 0.0 { 6 } else { 2 }).unwrap(),
            gps_time: Some(3e8 + i as f64 * 1e-5),
            extra_bytes: (i as u32).to_le_bytes().to_vec(),
            ..Default::default()
        })
        .unwrap();
    }
    w.close().unwrap();
}

#[test]
fn las_in_las_out_patches_only_xyz_and_bounds() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.las");
    let n = 40_000;
    make_las(&input, n);
    let params = Params {
        k: Some(12),
        iterations: Some(2),
        ..Params::default()
    };

    // The in-memory path: io::read, core::denoise, io::write.
    let set = io::read(&input).unwrap();
    let mem = core::denoise(set.positions(), &params, &Silent).unwrap();
    let expected = dir.path().join("mem.las");
    io::write(&expected, &set, &mem.positions, &ExtraFields::default()).unwrap();

    // The mapped path.
    let map = LasMap::open(&input).unwrap();
    assert_eq!(map.len(), n as u64);
    let mut read = Vec::new();
    map.for_each_chunk(&mut |_, c| {
        read.extend_from_slice(c);
        Ok(())
    })
    .unwrap();
    let bits = |v: &[[f64; 3]]| v.iter().map(|p| p.map(f64::to_bits)).collect::<Vec<_>>();
    assert_eq!(
        bits(&read),
        bits(set.positions()),
        "mapped X, Y, Z differ from the las crate's"
    );

    let tmp = dir.path().join("tmp");
    std::fs::create_dir(&tmp).unwrap();
    let options = Options {
        tile_points: Some(3_000),
        spill_dir: Some(tmp.clone()),
        ..Options::default()
    };
    let out = ooc::run(&map, &params, &options, &core::Silent).unwrap();
    assert!(out.report.tiles > 10);
    let output = dir.path().join("out.las");
    ooc::las::write_patched(&map, &output, out.positions.as_slice(), None).unwrap();
    drop(out);
    assert_eq!(
        std::fs::read_dir(&tmp).unwrap().count(),
        0,
        "temp files left"
    );

    let a = std::fs::read(&input).unwrap();
    let b = std::fs::read(&output).unwrap();
    let m = std::fs::read(&expected).unwrap();
    assert_eq!(a.len(), b.len(), "file length changed");
    let raw = las::raw::Header::read_from(&a[..]).unwrap();
    let (off, rl) = (
        raw.offset_to_point_data as usize,
        raw.point_data_record_length as usize,
    );
    let raw_m = las::raw::Header::read_from(&m[..]).unwrap();
    let off_m = raw_m.offset_to_point_data as usize;
    let mut xyz_changed = 0;
    for i in 0..a.len() {
        let in_bounds = (179..227).contains(&i);
        let in_xyz = i >= off && i < off + n * rl && (i - off) % rl < 12;
        if !in_bounds && !in_xyz {
            assert_eq!(a[i], b[i], "byte {i} changed");
        }
    }
    for p in 0..n {
        let r = off + p * rl;
        let rm = off_m + p * raw_m.point_data_record_length as usize;
        assert_eq!(
            &b[r..r + 12],
            &m[rm..rm + 12],
            "point {p}: X, Y, Z differ from in-memory"
        );
        xyz_changed += (a[r..r + 12] != b[r..r + 12]) as usize;
    }
    assert!(xyz_changed > n / 2, "only {xyz_changed} points moved");
    // Bounds: those of the points written.
    let raw_b = las::raw::Header::read_from(&b[..]).unwrap();
    let got = [
        raw_b.min_x,
        raw_b.max_x,
        raw_b.min_y,
        raw_b.max_y,
        raw_b.min_z,
        raw_b.max_z,
    ];
    let want = [
        raw_m.min_x,
        raw_m.max_x,
        raw_m.min_y,
        raw_m.max_y,
        raw_m.min_z,
        raw_m.max_z,
    ];
    assert_eq!(got, want, "header bounds");
    // And the las crate reads it back with every point.
    let back = io::read(&output).unwrap();
    assert_eq!(back.len(), n);
}
