//! `msdenoise-eval` on the command line: its table, and a reader that goes
//! away before the table is written.

use std::path::Path;
use std::process::{Command, Stdio};

fn gen(dir: &Path) -> (std::path::PathBuf, std::path::PathBuf) {
    let (cloud, mesh) = (dir.join("n.ply"), dir.join("gt.off"));
    let mesh_in = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/fandisk.off");
    let st = Command::new(env!("CARGO_BIN_EXE_msdenoise-gen"))
        .args(["--mesh".as_ref(), mesh_in.as_os_str()])
        .args(["--points", "3000", "--noise", "0.005", "--seed", "1", "-o"])
        .arg(&cloud)
        .arg("--mesh-out")
        .arg(&mesh)
        .stderr(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success());
    (cloud, mesh)
}

#[test]
fn prints_the_table_and_takes_a_closed_pipe_as_done() {
    let dir = std::env::temp_dir().join(format!("msdenoise-eval-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (cloud, mesh) = gen(&dir);
    let eval = || {
        let mut c = Command::new(env!("CARGO_BIN_EXE_msdenoise-eval"));
        c.arg("--mesh").arg(&mesh).arg(&cloud);
        c
    };
    let out = eval().output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.starts_with("points            3000\n"), "{text}");
    assert!(text.contains("p2m RMS"));

    // The reader closes before the evaluator writes (`... | head -1`):
    // no panic, no error status.
    let mut child = eval()
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let done = child.wait_with_output().unwrap();
    assert!(
        done.status.success(),
        "{}",
        String::from_utf8_lossy(&done.stderr)
    );
    assert!(
        done.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&done.stderr)
    );
    std::fs::remove_dir_all(&dir).ok();
}
