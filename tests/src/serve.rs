//! `meshpad serve`: the three services in one command, as a newcomer starts them.

use std::io::BufRead as _;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

use anyhow::{bail, Context as _};

use crate::{binary, free_port, repo};

/// A running `meshpad serve`, killed when dropped.
#[derive(Debug)]
pub struct Serve {
    /// The orchestrator's `host:port`.
    pub target: String,
    /// What it printed before `ready`.
    pub lines: Vec<String>,
    child: Child,
}

impl Serve {
    /// Starts `meshpad serve --listen 127.0.0.1:PORT --threads 1` and waits (up to 120 s)
    /// for its `ready` line.
    pub fn start() -> anyhow::Result<Serve> {
        let target = format!("127.0.0.1:{}", free_port()?);
        let mut child = Command::new(binary("meshpad")?)
            .args(["serve", "--listen", &target, "--threads", "1"])
            .current_dir(repo())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .context("starting meshpad serve")?;
        let stdout = child.stdout.take().context("no stdout")?;
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(stdout)
                .lines()
                .map_while(Result::ok)
            {
                let _ = tx.send(line);
            }
        });
        let mut serve = Serve {
            target,
            lines: Vec::new(),
            child,
        };
        while !serve.lines.iter().any(|l| l == "ready") {
            match rx.recv_timeout(Duration::from_secs(120)) {
                Ok(l) => serve.lines.push(l),
                Err(e) => bail!("meshpad serve printed no `ready` ({e}): {:?}", serve.lines),
            }
        }
        Ok(serve)
    }

    /// Its process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Waits for it to exit (after a signal sent by the caller).
    pub fn wait(&mut self) -> anyhow::Result<std::process::ExitStatus> {
        Ok(self.child.wait()?)
    }
}

impl Drop for Serve {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
