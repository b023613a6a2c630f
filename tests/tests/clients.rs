//! Clients of the running services written with other stacks: the Python client generated
//! from the proto (grpcio), and the `meshpad` command in client mode, whose files must be
//! the in-process command's files for the same seed.

use std::path::Path;
use std::process::Command;

use meshpad_e2e::{binary, free_port, repo, Cluster, Flags};

#[test]
fn the_python_client_drives_the_api() {
    let cluster = Cluster::start("python", Flags::default()).unwrap();
    let target = cluster
        .orchestrator
        .url
        .trim_start_matches("http://")
        .to_owned();
    let out = Command::new("python3")
        .arg(repo().join("clients/python/e2e_check.py"))
        .args(["--target", &target])
        .arg("--sketch")
        .arg(repo().join("examples/sketches/chair.png"))
        .args(["--import-file", "/usr/share/assimp/models/PLY/cube.ply"])
        .output()
        .expect("python3 runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    // Exit 3 means grpcio is missing: `pip install -r clients/python/requirements.txt`
    // (.ci/run does) — a failure here, not a skip.
    assert!(
        out.status.success(),
        "exit {:?}\nstdout: {stdout}\nstderr: {stderr}",
        out.status.code()
    );
    assert!(stdout.contains("\"ok\": true"), "{stdout}");
}

fn meshpad(args: &[&str]) -> std::process::Output {
    Command::new(binary("meshpad").unwrap())
        .args(args)
        .current_dir(repo())
        .output()
        .unwrap()
}

fn ok(o: &std::process::Output) {
    assert!(
        o.status.success(),
        "exit {:?}: {}{}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn the_cli_as_a_client_writes_what_it_writes_in_process() {
    let cluster = Cluster::start("cli", Flags::default()).unwrap();
    let url = cluster.orchestrator.url.clone();
    let dir = cluster.dir.clone();
    let p = |name: &str| dir.join(name).display().to_string();
    let common = [
        "--view",
        "top-front-left",
        "--seed",
        "4",
        "--candidates",
        "2",
        "--threads",
        "1",
    ];

    let mut local: Vec<&str> = vec!["generate", "examples/sketches/chair.png", "-o"];
    let (lg, rg) = (p("local.glb"), p("remote.glb"));
    let (ls, rs) = (p("local.png"), p("remote.png"));
    local.extend([lg.as_str(), "--sketch-out", ls.as_str()]);
    local.extend(common);
    ok(&meshpad(&local));
    let mut remote: Vec<&str> = vec!["generate", "examples/sketches/chair.png", "-o"];
    remote.extend([
        rg.as_str(),
        "--sketch-out",
        rs.as_str(),
        "--server",
        url.as_str(),
    ]);
    remote.extend(common);
    ok(&meshpad(&remote));
    let read = |f: &str| std::fs::read(Path::new(f)).unwrap();
    assert_eq!(read(&lg), read(&rg), "the meshes differ");
    assert_eq!(read(&ls), read(&rs), "the sketches differ");

    // An edit of that mesh both ways, the old sketch the one just written.
    let (le, re) = (p("local-edit.glb"), p("remote-edit.glb"));
    let chair = repo()
        .join("examples/sketches/table.png")
        .display()
        .to_string();
    for (out, server) in [(&le, None), (&re, Some(url.as_str()))] {
        let mut a = vec![
            "edit",
            lg.as_str(),
            "--old",
            ls.as_str(),
            "--new",
            chair.as_str(),
            "-o",
            out.as_str(),
        ];
        a.extend(common);
        if let Some(s) = server {
            a.extend(["--server", s]);
        }
        ok(&meshpad(&a));
    }
    assert_eq!(read(&le), read(&re), "the edits differ");

    ok(&meshpad(&["health", "--server", &url]));

    // Exit codes: 2 for what the server calls INVALID_ARGUMENT, 3 when it cannot be reached.
    let broken = p("broken.png");
    std::fs::write(&broken, b"\x89PNG\r\n\x1a\nnot really").unwrap();
    let o = meshpad(&[
        "generate",
        &broken,
        "--view",
        "top-left",
        "-o",
        &p("x.glb"),
        "--server",
        &url,
    ]);
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(String::from_utf8_lossy(&o.stderr).contains("sketch.png"));
    let nowhere = format!("http://127.0.0.1:{}", free_port().unwrap());
    let o = meshpad(&[
        "generate",
        "examples/sketches/chair.png",
        "--view",
        "top-left",
        "-o",
        &p("y.glb"),
        "--server",
        &nowhere,
    ]);
    assert_eq!(
        o.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let o = meshpad(&["health", "--server", &nowhere]);
    assert_eq!(o.status.code(), Some(3));
}
