//! `pucl train` on bad input: a one-line error naming the problem, a non-zero exit, no output files.

use std::path::Path;
use std::process::Command;

fn pucl_train(dir: &Path, args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_pucl"))
        .current_dir(dir)
        .arg("train")
        .args(args)
        .output()
        .expect("the pucl binary runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn files_in(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn bad_input_fails_with_one_line_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("short.csv"), "traj,t,x,y\n0,0,1,2\n").unwrap();
    let cases: [(&[&str], &str); 6] = [
        (&["--env", "point-nowhere"], "point-nowhere"),
        (&["--env", "point-circle", "--set", "pu.alpah=0.1"], "alpah"),
        (
            &["--env", "point-circle", "--set", "iterations=many"],
            "iterations",
        ),
        (
            &["--env", "point-circle", "--demos", "missing.csv"],
            "missing.csv",
        ),
        (&["--env", "point-circle", "--demos", "short.csv"], "column"),
        (
            &[
                "--env",
                "point-circle",
                "--demos",
                "short.csv",
                "--out",
                "/proc/no/such/dir/m.pucl",
            ],
            "short.csv",
        ),
    ];
    for (args, needle) in cases {
        let (ok, stderr) = pucl_train(d, args);
        assert!(!ok, "{args:?} succeeded");
        let lines: Vec<&str> = stderr.lines().collect();
        assert_eq!(lines.len(), 1, "{args:?}: not one line: {stderr}");
        assert!(
            lines[0].starts_with("error: ") && lines[0].contains(needle),
            "{args:?}: {stderr}"
        );
        assert_eq!(
            files_in(d),
            vec!["short.csv".to_string()],
            "{args:?} left files behind"
        );
    }
}

#[test]
fn unwritable_output_is_refused_before_training() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let demos = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/demos/point-circle.csv");
    let (ok, stderr) = pucl_train(
        d,
        &[
            "--env",
            "point-circle",
            "--demos",
            demos.to_str().unwrap(),
            "--out",
            "/proc/no/such/m.pucl",
        ],
    );
    assert!(!ok);
    assert!(
        stderr.trim().starts_with("error: cannot write to"),
        "{stderr}"
    );
    assert_eq!(stderr.trim().lines().count(), 1);
    assert!(
        files_in(d).is_empty(),
        "files were written: {:?}",
        files_in(d)
    );
}
