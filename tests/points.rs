//! `job::points::denoise_points`, the entry for points held in memory (the
//! Python package's arrays): the positions, new fields and noise classes
//! `job::run` writes for a file holding the same points.

use crate::common::cube;
use crate::lidar::{tile, write_las};
use msdenoise::io;
use msdenoise::job::{self, points, Job, NewFields};
use msdenoise::progress::Silent;

/// A scalar column of a set read back, by name.
fn column(set: &io::PointSet, name: &str) -> Vec<f64> {
    set.scalar(name)
        .unwrap_or_else(|| panic!("no {name} in the output"))
}

#[test]
fn points_in_memory_equal_the_file_run() {
    let dir = tempfile::tempdir().unwrap();
    let case = cube(8000, 0.005, 21);
    let input = dir.path().join("in.ply");
    crate::common::write_cloud(&input, &case.noisy);
    let mut job = Job::new(&input, dir.path().join("out.ply"));
    job.fields = NewFields {
        segment: true,
        normal: true,
        displacement: true,
    };
    job::run(&job, &Silent).unwrap();
    let out = points::denoise_points(&case.noisy, None, &job, &Silent).unwrap();
    let written = io::read(&job.output).unwrap();
    assert_eq!(out.positions, written.positions());
    assert_ne!(out.positions, case.noisy, "nothing moved");
    let labels = out.labels.as_ref().expect("segment labels");
    let segment = column(&written, "segment");
    assert!(labels.iter().zip(&segment).all(|(&l, &s)| l as f64 == s));
    let normals = ["nx", "ny", "nz"].map(|n| column(&written, n));
    for (i, n) in out.normals.iter().enumerate() {
        for a in 0..3 {
            // Written as PLY floats.
            assert_eq!(n[a] as f32 as f64, normals[a][i]);
        }
    }
    assert_eq!(
        out.displacement.as_deref(),
        Some(&column(&written, "displacement")[..])
    );
    assert_eq!(out.report.engine, "in-memory");
    assert_eq!(out.report.points, case.noisy.len() as u64);
}

#[test]
fn classes_in_memory_select_and_flag_as_the_file_run_does() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("tile.las");
    write_las(&input, &tile(6000, 0.2, 5), true);
    let mut job = Job::new(&input, dir.path().join("out.ply"));
    job.noise_class = Some(job::DEFAULT_NOISE_CLASS);
    job::run(&job, &Silent).unwrap();
    let set = io::read(&input).unwrap();
    let classes = io::classes_of(&set).expect("a LAS file has classes");
    let out = points::denoise_points(set.positions(), Some(&classes), &job, &Silent).unwrap();
    let written = io::read(&job.output).unwrap();
    assert_eq!(out.positions, written.positions());
    let class: Vec<u8> = column(&written, "classification")
        .iter()
        .map(|&c| c as u8)
        .collect();
    assert_eq!(out.classification.as_deref(), Some(&class[..]));
    let flagged = out.noise_flags().iter().filter(|&&f| f).count();
    assert!(flagged > 0, "no outlier flagged");
    assert_eq!(flagged as u64, out.report.surface.flagged());
    // The crowns (class 5) are not selected: not moved.
    for ((p, q), c) in set.positions().iter().zip(&out.positions).zip(&classes) {
        if c.class == 5 {
            assert_eq!(p, q);
        }
    }
}

#[test]
fn classes_must_match_the_points() {
    let case = cube(100, 0.005, 3);
    let job = Job::new("<array>", "<array>");
    let classes = vec![io::PointClass::default(); 99];
    let e = points::denoise_points(&case.noisy, Some(&classes), &job, &Silent)
        .err()
        .expect("99 classes for 100 points");
    assert!(e.to_string().contains("99 classes for 100 points"), "{e}");
}
