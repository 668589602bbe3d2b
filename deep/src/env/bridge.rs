//! The simulator bridge: a task of the suites runs in a child Python process
//! (`deep/python/successrl_sim`) that speaks a small binary protocol over its
//! stdin/stdout (specified in `deep/python/successrl_sim/protocol.py`). Simulator
//! reward and reset logic stays in the benchmarks' own packages; the pipe costs a few
//! microseconds per step (`BENCHMARKS.md`).
//!
//! A child started with [`Render`] can record an episode to an MP4 file
//! ([`Environment::record_next_episode`]): frames are rendered and encoded in the child
//! and written when the episode ends, so no pixels cross the pipe.
//!
//! A child that crashes, hangs past the timeout, sends a malformed frame or non-finite
//! values ends with a one-line error naming the task, the step, the cause (the child's
//! own report or the last line of its stderr) and the log file that holds the child's
//! whole stderr tail (its traceback; [`set_log_dir`]); the child is killed and reaped
//! (no zombies), and the bridge refuses further calls.

use super::pipe::PipeReader;
use super::suites::Task;
use super::{EnvSpec, Environment, Step};
use std::collections::VecDeque;
use std::io::{BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};

const MAGIC: &[u8; 4] = b"SRL1";
const OK: u8 = 0;
const ERROR: u8 = 1;
const TERMINATED: u8 = 1;
const TRUNCATED: u8 = 2;
const SUCCESS: u8 = 4;
/// Bytes of the child's stderr kept for error messages.
const STDERR_TAIL: usize = 4000;

/// The file of a run's directory that failed children's reports go to.
pub const LOG: &str = "simulator.log";

/// Where [`Bridge`] failures write their full report: a run's directory while it trains.
static LOG_DIR: Mutex<Option<PathBuf>> = Mutex::new(None);

/// The file a failed child's whole report goes to: [`LOG`] in `dir` (a run sets its
/// directory), or with `None` one per process in the temporary folder.
pub fn set_log_dir(dir: Option<&Path>) {
    *LOG_DIR.lock().unwrap_or_else(|e| e.into_inner()) = dir.map(Path::to_path_buf);
}

/// The log file of [`set_log_dir`].
pub fn log_file() -> PathBuf {
    match &*LOG_DIR.lock().unwrap_or_else(|e| e.into_inner()) {
        Some(dir) => dir.join(LOG),
        None => {
            std::env::temp_dir().join(format!("successrl-simulator-{}.log", std::process::id()))
        }
    }
}

/// Where the interpreter and the package are, and how long to wait for the child.
#[derive(Clone, Debug)]
pub struct BridgeOptions {
    pub python: PathBuf,
    /// The folder holding the `successrl_sim` package (put on `PYTHONPATH`).
    pub package_dir: PathBuf,
    /// For the child to start and build the environment.
    pub start_timeout: Duration,
    /// For one reset or step.
    pub step_timeout: Duration,
    /// More server flags (the collectors of `successrl data collect`).
    pub extra_args: Vec<String>,
    /// Offscreen rendering for recorded episodes (off: the child runs with
    /// `MUJOCO_GL=disable`).
    pub render: Option<Render>,
}

/// The frames of recorded episodes: their size and MuJoCo's GL backend (`MUJOCO_GL`,
/// from [`gl_backend`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Render {
    pub width: u32,
    pub height: u32,
    pub gl: String,
}

/// The `MUJOCO_GL` backend offscreen rendering works with here: `MUJOCO_GL` if it names
/// one (`egl`, `osmesa`, `glfw`), else the first of `egl` and `osmesa` with which the
/// child renders a test frame. Otherwise a one-line error naming what each one said.
pub fn gl_backend(options: &BridgeOptions) -> Result<String, String> {
    let wanted = std::env::var("MUJOCO_GL").ok();
    let candidates: Vec<&str> = match wanted.as_deref() {
        Some(b @ ("egl" | "osmesa" | "glfw")) => vec![b],
        _ => vec!["egl", "osmesa"],
    };
    let mut failures = Vec::new();
    for backend in candidates {
        let out = Command::new(&options.python)
            .args(["-m", "successrl_sim.render", "--probe"])
            .env("PYTHONPATH", &options.package_dir)
            .env("MUJOCO_GL", backend)
            .stdin(Stdio::null())
            .output()
            .map_err(|e| format!("cannot start {}: {e}", options.python.display()))?;
        if out.status.success() {
            return Ok(backend.to_string());
        }
        let stderr = String::from_utf8_lossy(&out.stderr);
        let last = stderr.lines().rev().find(|l| !l.trim().is_empty());
        failures.push(format!(
            "MUJOCO_GL={backend}: {}",
            last.map_or_else(|| out.status.to_string(), |l| l.trim().to_string())
        ));
    }
    Err(format!(
        "MuJoCo cannot render offscreen here ({}); install EGL (Debian: libegl1 \
         libegl-mesa0 libgl1-mesa-dri) or OSMesa (libosmesa6), or set MUJOCO_GL to a \
         backend that works",
        failures.join("; ")
    ))
}

impl BridgeOptions {
    /// Finds the interpreter and the `successrl_sim` package, first match wins:
    ///
    /// 1. `SUCCESSRL_PYTHON`: the interpreter (any Python with the packages of
    ///    `deep/python/requirements.txt`); the package still comes from below.
    /// 2. `SUCCESSRL_HOME`: a folder laid out as an install, `python/successrl_sim/` and
    ///    `venv/bin/python` (the venv is not needed with `SUCCESSRL_PYTHON`).
    /// 3. `PREFIX/share/successrl/` for an executable `PREFIX/bin/successrl`: the same
    ///    layout beside it (what `make install PREFIX=…` writes).
    /// 4. The source tree this binary was built from: `deep/python/` and the
    ///    repository's `.venv-sim` (made by `make setup`), for developers.
    ///
    /// A home of 2 or 3 that exists but is incomplete is an error, not a fall-through:
    /// an install that half works would otherwise pick up a stale tree. The step timeout
    /// comes from `SUCCESSRL_SIM_TIMEOUT` (seconds, default 60).
    pub fn from_env() -> Result<Self, String> {
        let var = |name: &str| std::env::var_os(name).map(PathBuf::from);
        let (python, package_dir) = locate(
            var("SUCCESSRL_PYTHON"),
            var("SUCCESSRL_HOME"),
            std::env::current_exe().ok(),
            &PathBuf::from(env!("CARGO_MANIFEST_DIR")),
        )?;
        let step = match std::env::var("SUCCESSRL_SIM_TIMEOUT") {
            Ok(v) => v
                .parse::<f64>()
                .ok()
                .filter(|s| *s > 0.0)
                .ok_or_else(|| format!("SUCCESSRL_SIM_TIMEOUT={v}: expected seconds > 0"))?,
            Err(_) => 60.0,
        };
        Ok(Self {
            python,
            package_dir,
            start_timeout: Duration::from_secs_f64(step.max(120.0)),
            step_timeout: Duration::from_secs_f64(step),
            extra_args: Vec::new(),
            render: None,
        })
    }

    /// `PYTHONPATH` for the child: the package first, then the caller's own entries (so a
    /// user's environment module is found as in their shell).
    pub fn python_path(&self) -> std::ffi::OsString {
        let mut paths = vec![self.package_dir.clone()];
        if let Some(own) = std::env::var_os("PYTHONPATH") {
            paths.extend(std::env::split_paths(&own));
        }
        std::env::join_paths(paths).unwrap_or_else(|_| self.package_dir.clone().into())
    }
}

/// The install layout's interpreter, relative to a home.
pub const HOME_PYTHON: &str = "venv/bin/python";
/// The install layout's package folder (put on `PYTHONPATH`), relative to a home.
pub const HOME_PACKAGE: &str = "python";

/// The search of [`BridgeOptions::from_env`] on explicit inputs: the interpreter and the
/// folder holding `successrl_sim`. `tree` is the `deep/` crate folder of the build.
pub fn locate(
    python_var: Option<PathBuf>,
    home_var: Option<PathBuf>,
    exe: Option<PathBuf>,
    tree: &Path,
) -> Result<(PathBuf, PathBuf), String> {
    let has_package = |dir: &Path| dir.join("successrl_sim/__main__.py").is_file();
    let home = |home: &Path, what: &str| -> Result<(PathBuf, PathBuf), String> {
        let package = home.join(HOME_PACKAGE);
        if !has_package(&package) {
            return Err(format!(
                "{what} {} has no {HOME_PACKAGE}/successrl_sim (an install holds \
                 {HOME_PACKAGE}/successrl_sim and {HOME_PYTHON}: `make install` writes one)",
                home.display()
            ));
        }
        let python = python_var.clone().unwrap_or_else(|| home.join(HOME_PYTHON));
        if !python.exists() {
            return Err(format!(
                "{what} {} has no interpreter {} (an install holds {HOME_PACKAGE}/successrl_sim \
                 and {HOME_PYTHON}: `make install` writes one; or set SUCCESSRL_PYTHON)",
                home.display(),
                python.display()
            ));
        }
        Ok((python, package))
    };
    if let Some(dir) = home_var {
        return home(&dir, "SUCCESSRL_HOME");
    }
    let beside = exe
        .as_deref()
        .and_then(Path::parent)
        .and_then(Path::parent)
        .map(|prefix| prefix.join("share/successrl"));
    if let Some(dir) = beside.as_deref().filter(|d| d.is_dir()) {
        return home(dir, "the install beside the executable,");
    }
    let package = tree.join("python");
    if has_package(&package) {
        let python = python_var.unwrap_or_else(|| tree.join("../.venv-sim/bin/python"));
        if !python.exists() {
            return Err(format!(
                "the simulator interpreter {} does not exist: run `make setup` (it makes \
                 .venv-sim from deep/python/requirements.txt) or set SUCCESSRL_PYTHON to a \
                 Python with those packages",
                python.display()
            ));
        }
        return Ok((python, package));
    }
    Err(format!(
        "cannot find the simulator bridge: SUCCESSRL_HOME is unset, there is no {} beside \
         the executable and the source tree {} is gone; run `make install` or set \
         SUCCESSRL_HOME to a folder holding {HOME_PACKAGE}/successrl_sim and {HOME_PYTHON}",
        beside.map_or("share/successrl".into(), |d| d.display().to_string()),
        tree.display()
    ))
}

/// What the parent waits for after a request.
enum Expect {
    Hello,
    Reset,
    Step,
}

/// A child's answer.
enum Frame {
    Hello {
        obs_dim: u32,
        action_dim: u32,
    },
    Obs(Vec<f32>),
    Step {
        reward: f64,
        flags: u8,
        obs: Vec<f32>,
    },
    Error(String),
}

/// One simulator task in a child process.
pub struct Bridge {
    /// The environment's name, for error messages.
    name: String,
    spec: EnvSpec,
    child: Child,
    stdin: Option<ChildStdin>,
    stdout: BufReader<PipeReader>,
    stderr: Arc<Mutex<VecDeque<u8>>>,
    timeout: Duration,
    /// Agent steps since the last reset (for error messages).
    t: usize,
    /// Set after a failure: the child is gone.
    dead: Option<String>,
    /// Whether the child was started with rendering ([`BridgeOptions::render`]).
    renders: bool,
    /// Where the episode of the next reset is recorded.
    record: Option<PathBuf>,
    /// The interpreter, named when it lacks a package.
    python: PathBuf,
}

impl Bridge {
    /// Starts the child for `task` and checks its dimensions against the registry.
    pub fn start(task: &Task, options: &BridgeOptions) -> Result<Self, String> {
        let mut args: Vec<String> = ["--source", &task.source, "--name", &task.id]
            .map(String::from)
            .into();
        args.extend([
            "--episode-steps".into(),
            task.episode_steps.to_string(),
            "--action-repeat".into(),
            task.action_repeat.to_string(),
        ]);
        if let Some(fault) = &task.fault {
            args.extend(["--fault".into(), fault.clone()]);
        }
        Self::spawn(
            task.spec(),
            &args,
            "the registry (deep/src/env/tasks.toml)",
            options,
        )
    }

    /// Starts a child with the server flags `args` for an environment whose facts are
    /// `spec` (`from` says where they come from, for the dimension check's message).
    pub fn spawn(
        spec: EnvSpec,
        args: &[String],
        from: &str,
        options: &BridgeOptions,
    ) -> Result<Self, String> {
        let name = spec.name.clone();
        let mut cmd = Command::new(&options.python);
        crate::stop_request::shield(&mut cmd)
            .arg("-m")
            .arg("successrl_sim")
            .args(args)
            .args(&options.extra_args)
            .env("PYTHONPATH", options.python_path())
            .env("PYTHONUNBUFFERED", "1")
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        match &options.render {
            Some(r) => cmd
                .args(["--render", &format!("{}x{}", r.width, r.height)])
                .env("MUJOCO_GL", &r.gl),
            None => cmd.env("MUJOCO_GL", "disable"),
        };
        let mut child = cmd
            .spawn()
            .map_err(|e| format!("{name}: cannot start {}: {e}", options.python.display()))?;
        let stdin = child.stdin.take();
        let stdout = child.stdout.take().expect("piped stdout");
        let stderr_pipe = child.stderr.take().expect("piped stderr");

        let stderr = Arc::new(Mutex::new(VecDeque::new()));
        let tail = Arc::clone(&stderr);
        thread::spawn(move || keep_tail(stderr_pipe, &tail));

        let stdout = PipeReader::new(stdout)
            .map_err(|e| format!("{name}: cannot set up the child's pipe: {e}"))?;
        let dims = (spec.obs_dim, spec.action_dim);

        let mut bridge = Self {
            name,
            spec,
            child,
            stdin,
            stdout: BufReader::new(stdout),
            stderr,
            timeout: options.start_timeout,
            t: 0,
            dead: None,
            renders: options.render.is_some(),
            record: None,
            python: options.python.clone(),
        };
        match bridge.exchange(None, Expect::Hello, "starting")? {
            Frame::Hello {
                obs_dim,
                action_dim,
            } if (obs_dim as usize, action_dim as usize) == dims => {}
            Frame::Hello {
                obs_dim,
                action_dim,
            } => {
                return Err(bridge.fail(&format!(
                    "the simulator has {obs_dim}-d observations and {action_dim}-d actions, \
                     {from} says {} and {}",
                    dims.0, dims.1
                )));
            }
            _ => return Err(bridge.fail("answered the start with a wrong frame")),
        }
        bridge.timeout = options.step_timeout;
        Ok(bridge)
    }

    /// Asks the child to quit and waits up to `timeout` for a clean exit (collectors
    /// write their dataset then); anything else is an error with its stderr tail.
    pub fn finish(mut self, timeout: Duration) -> Result<(), String> {
        self.write(b"Q", "finishing")?;
        self.stdin = None;
        let deadline = Instant::now() + timeout;
        loop {
            match self.child.try_wait() {
                Ok(Some(status)) if status.success() => {
                    self.dead = Some("finished".into());
                    return Ok(());
                }
                Ok(Some(_)) => return Err(self.fail("failed while finishing")),
                Ok(None) if Instant::now() > deadline => {
                    return Err(self.fail(&format!(
                        "did not finish within {:.0} s",
                        timeout.as_secs_f64()
                    )));
                }
                Ok(None) => thread::sleep(Duration::from_millis(20)),
                Err(e) => return Err(self.fail(&format!("could not be waited for ({e})"))),
            }
        }
    }

    /// The child's process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Sends `request` (if any), then reads the answer within the timeout.
    fn exchange(
        &mut self,
        request: Option<&[u8]>,
        expect: Expect,
        what: &str,
    ) -> Result<Frame, String> {
        if let Some(e) = &self.dead {
            return Err(e.clone());
        }
        if let Some(bytes) = request {
            self.write(bytes, what)?;
        }
        self.stdout.get_mut().deadline = Some(Instant::now() + self.timeout);
        match read_frame(&mut self.stdout, &expect, self.spec.obs_dim) {
            Ok(Frame::Error(msg)) => Err(self.fail(&format!("reported while {what}: {msg}"))),
            Ok(frame) => Ok(frame),
            Err(ReadError::TimedOut) => Err(self.fail(&format!(
                "did not answer within {:.0} s while {what} (hung?)",
                self.timeout.as_secs_f64()
            ))),
            Err(ReadError::Other(e)) => Err(self.fail(&format!("{e} while {what}"))),
        }
    }

    fn write(&mut self, bytes: &[u8], what: &str) -> Result<(), String> {
        let stdin = self.stdin.as_mut().expect("stdin is open while alive");
        match stdin.write_all(bytes).and_then(|_| stdin.flush()) {
            Ok(()) => Ok(()),
            Err(e) => Err(self.fail(&format!("could not be written to while {what}: {e}"))),
        }
    }

    /// Kills and reaps the child and builds the one-line error: the task, the step, `what`
    /// happened, the exit status, the last line of the child's stderr and where its whole
    /// stderr tail was written ([`log_file`]).
    fn fail(&mut self, what: &str) -> String {
        let _ = self.child.kill();
        let status = self.child.wait().ok();
        // Let the stderr reader drain what the child wrote before it died.
        let deadline = Instant::now() + Duration::from_millis(200);
        while Instant::now() < deadline && Arc::strong_count(&self.stderr) > 1 {
            thread::sleep(Duration::from_millis(5));
        }
        let tail: Vec<u8> = self
            .stderr
            .lock()
            .expect("stderr buffer")
            .iter()
            .copied()
            .collect();
        let tail = String::from_utf8_lossy(&tail);
        let status = status.map_or("unknown".into(), |s| s.to_string());
        let what = what.split_whitespace().collect::<Vec<_>>().join(" ");
        let head = format!(
            "{} (episode step {}): the simulator child {what}; it ended with {status}",
            self.name, self.t
        );
        let last = tail.lines().rev().map(str::trim).find(|l| !l.is_empty());
        let mut msg = head.clone();
        if let Some(last) = last.filter(|l| !what.contains(l)) {
            msg.push_str(&format!("; its stderr ends with: {last}"));
        }
        // A partial environment: the package to install, not the import's traceback.
        if tail.contains("ModuleNotFoundError") || tail.contains("successrl_sim: cannot import") {
            msg.push_str(&format!(
                " ({} lacks a package of deep/python/requirements.txt: `make setup` makes the \
                 simulator venv, or pip install -r it into SUCCESSRL_PYTHON's environment)",
                self.python.display()
            ));
        }
        let log = log_file();
        let written = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&log)
            .and_then(|mut f| writeln!(f, "{head}\nstderr:\n{}\n", tail.trim_end()));
        if written.is_ok() {
            msg.push_str(&format!("; full log: {}", log.display()));
        }
        self.stdin = None;
        self.dead = Some(msg.clone());
        msg
    }

    fn check_finite(&mut self, obs: &[f32], reward: f64) -> Result<(), String> {
        if !reward.is_finite() {
            return Err(self.fail(&format!("returned a non-finite reward {reward}")));
        }
        if let Some(i) = obs.iter().position(|x| !x.is_finite()) {
            return Err(self.fail(&format!(
                "returned a non-finite observation ({} at index {i})",
                obs[i]
            )));
        }
        Ok(())
    }
}

impl Environment for Bridge {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<f32>, String> {
        let record = self.record.take();
        let mut request = vec![if record.is_some() { b'V' } else { b'R' }];
        request.extend_from_slice(&seed.to_le_bytes());
        if let Some(path) = &record {
            let path = path.to_string_lossy();
            request.extend_from_slice(&(path.len() as u32).to_le_bytes());
            request.extend_from_slice(path.as_bytes());
        }
        self.t = 0;
        match self.exchange(Some(&request), Expect::Reset, "resetting")? {
            Frame::Obs(obs) => {
                self.check_finite(&obs, 0.0)?;
                Ok(obs)
            }
            _ => Err(self.fail("answered a reset with a wrong frame")),
        }
    }

    fn send(&mut self, action: &[f32]) -> Result<(), String> {
        if let Some(e) = &self.dead {
            return Err(e.clone());
        }
        assert_eq!(action.len(), self.spec.action_dim, "action size");
        let mut request = Vec::with_capacity(1 + 4 * action.len());
        request.push(b'S');
        action
            .iter()
            .for_each(|a| request.extend_from_slice(&a.to_le_bytes()));
        self.write(&request, "stepping")
    }

    fn receive(&mut self) -> Result<Step, String> {
        self.t += 1;
        match self.exchange(None, Expect::Step, "stepping")? {
            Frame::Step { reward, flags, obs } => {
                self.check_finite(&obs, reward)?;
                Ok(Step {
                    obs,
                    reward,
                    terminated: flags & TERMINATED != 0,
                    truncated: flags & TRUNCATED != 0,
                    success: flags & SUCCESS != 0,
                })
            }
            _ => Err(self.fail("answered a step with a wrong frame")),
        }
    }

    fn record_next_episode(&mut self, path: &Path) -> Result<(), String> {
        if !self.renders {
            return Err(format!(
                "{}: the simulator child was started without rendering",
                self.name
            ));
        }
        if path.to_str().is_none() {
            return Err(format!("{}: not a UTF-8 path", path.display()));
        }
        self.record = Some(path.to_path_buf());
        Ok(())
    }

    /// MuJoCo state export is not wired through the bridge yet: a resumed run starts a
    /// new episode.
    fn snapshot(&self) -> Option<Vec<f64>> {
        None
    }

    fn restore(&mut self, _state: &[f64]) -> Result<(), String> {
        Err(format!(
            "{}: the bridge cannot restore a mid-episode state",
            self.name
        ))
    }
}

impl Drop for Bridge {
    fn drop(&mut self) {
        if self.dead.is_some() {
            return;
        }
        if let Some(mut stdin) = self.stdin.take() {
            let _ = stdin.write_all(b"Q").and_then(|_| stdin.flush());
        }
        let deadline = Instant::now() + Duration::from_secs(2);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            thread::sleep(Duration::from_millis(5));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Keeps the last [`STDERR_TAIL`] bytes the child writes to stderr.
pub(crate) fn keep_tail(pipe: impl Read, tail: &Mutex<VecDeque<u8>>) {
    let mut pipe = BufReader::new(pipe);
    let mut chunk = [0u8; 1024];
    while let Ok(n) = pipe.read(&mut chunk) {
        if n == 0 {
            break;
        }
        let mut buf = tail.lock().expect("stderr buffer");
        buf.extend(&chunk[..n]);
        let excess = buf.len().saturating_sub(STDERR_TAIL);
        buf.drain(..excess);
    }
}

enum ReadError {
    TimedOut,
    Other(String),
}

fn read_frame(r: &mut impl Read, expect: &Expect, obs_dim: usize) -> Result<Frame, ReadError> {
    let eof = |e: std::io::Error| match e.kind() {
        std::io::ErrorKind::TimedOut => ReadError::TimedOut,
        _ => ReadError::Other(format!("ended its output mid-frame ({e})")),
    };
    if let Expect::Hello = expect {
        let mut hello = [0u8; 12];
        r.read_exact(&mut hello[..5]).map_err(eof)?;
        if hello[0] == ERROR && &hello[..4] != MAGIC {
            // The child failed before its hello (building the environment) and says why.
            let len = u32::from_le_bytes(hello[1..5].try_into().expect("4 bytes")) as usize;
            let mut msg = vec![0u8; len.min(1 << 20)];
            r.read_exact(&mut msg).map_err(eof)?;
            return Ok(Frame::Error(String::from_utf8_lossy(&msg).into_owned()));
        }
        r.read_exact(&mut hello[5..]).map_err(eof)?;
        if &hello[..4] != MAGIC {
            return Err(ReadError::Other(format!(
                "sent {:?} instead of the hello frame",
                &hello[..4]
            )));
        }
        return Ok(Frame::Hello {
            obs_dim: u32::from_le_bytes(hello[4..8].try_into().expect("4 bytes")),
            action_dim: u32::from_le_bytes(hello[8..12].try_into().expect("4 bytes")),
        });
    }
    let mut status = [0u8; 1];
    r.read_exact(&mut status).map_err(eof)?;
    match status[0] {
        OK => {}
        ERROR => {
            let mut len = [0u8; 4];
            r.read_exact(&mut len).map_err(eof)?;
            let mut msg = vec![0u8; u32::from_le_bytes(len) as usize];
            r.read_exact(&mut msg).map_err(eof)?;
            return Ok(Frame::Error(String::from_utf8_lossy(&msg).into_owned()));
        }
        other => {
            return Err(ReadError::Other(format!(
                "sent a malformed frame (status byte {other})"
            )));
        }
    }
    let mut head = [0u8; 9];
    if let Expect::Step = expect {
        r.read_exact(&mut head).map_err(eof)?;
    }
    let mut raw = vec![0u8; 4 * obs_dim];
    r.read_exact(&mut raw).map_err(eof)?;
    let obs = raw
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes(b.try_into().expect("4 bytes")))
        .collect();
    Ok(match expect {
        Expect::Step => Frame::Step {
            reward: f64::from_le_bytes(head[..8].try_into().expect("8 bytes")),
            flags: head[8],
            obs,
        },
        _ => Frame::Obs(obs),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A folder in the install layout; `venv` says whether it has the interpreter.
    fn home(root: &Path, venv: bool) -> PathBuf {
        std::fs::create_dir_all(root.join("python/successrl_sim")).unwrap();
        std::fs::write(root.join("python/successrl_sim/__main__.py"), "").unwrap();
        if venv {
            std::fs::create_dir_all(root.join("venv/bin")).unwrap();
            std::fs::write(root.join(HOME_PYTHON), "").unwrap();
        }
        root.to_path_buf()
    }

    /// SUCCESSRL_HOME, then beside the executable, then the tree; SUCCESSRL_PYTHON only
    /// replaces the interpreter.
    #[test]
    fn the_search_order_is_home_then_beside_the_exe_then_the_tree() {
        let tmp = tempfile::tempdir().unwrap();
        let t = tmp.path();
        let tree = t.join("repo/deep");
        home(&tree, false);
        std::fs::create_dir_all(t.join("repo/.venv-sim/bin")).unwrap();
        std::fs::write(t.join("repo/.venv-sim/bin/python"), "").unwrap();
        let user = home(&t.join("home"), true);
        let prefix = home(&t.join("prefix/share/successrl"), true);
        std::fs::create_dir_all(t.join("prefix/bin")).unwrap();
        let exe = Some(t.join("prefix/bin/successrl"));
        let elsewhere = Some(t.join("elsewhere/bin/successrl"));

        let (py, pkg) = locate(None, Some(user.clone()), exe.clone(), &tree).unwrap();
        assert_eq!((py, pkg), (user.join(HOME_PYTHON), user.join("python")));
        let (py, pkg) = locate(None, None, exe.clone(), &tree).unwrap();
        assert_eq!((py, pkg), (prefix.join(HOME_PYTHON), prefix.join("python")));
        let (py, pkg) = locate(None, None, elsewhere.clone(), &tree).unwrap();
        assert_eq!(pkg, tree.join("python"));
        assert!(py.ends_with(".venv-sim/bin/python"), "{}", py.display());
        let mine = t.join("my-python");
        std::fs::write(&mine, "").unwrap();
        let (py, pkg) = locate(Some(mine.clone()), None, exe, &tree).unwrap();
        assert_eq!((py, pkg), (mine, prefix.join("python")));
        // No tree, no install: one line naming what was looked for.
        let e = locate(None, None, elsewhere, &t.join("gone/deep")).unwrap_err();
        assert!(
            e.contains("SUCCESSRL_HOME") && e.contains("make install"),
            "{e}"
        );
        assert!(e.contains("gone/deep") && !e.contains('\n'), "{e}");
    }

    /// An incomplete home is an error naming what it lacks, not a fall-through to the tree.
    #[test]
    fn an_incomplete_home_is_an_error() {
        let tmp = tempfile::tempdir().unwrap();
        let t = tmp.path();
        let tree = home(&t.join("repo/deep"), false);
        let empty = t.join("empty");
        std::fs::create_dir_all(&empty).unwrap();
        let e = locate(None, Some(empty), None, &tree).unwrap_err();
        assert!(e.starts_with("SUCCESSRL_HOME ") && e.contains("python/successrl_sim"));
        let no_venv = home(&t.join("novenv"), false);
        let e = locate(None, Some(no_venv.clone()), None, &tree).unwrap_err();
        assert!(
            e.contains(HOME_PYTHON) && e.contains("SUCCESSRL_PYTHON"),
            "{e}"
        );
        std::fs::create_dir_all(t.join("bin")).unwrap();
        home(&t.join("share/successrl"), false);
        let e = locate(None, None, Some(t.join("bin/successrl")), &tree).unwrap_err();
        assert!(e.contains("beside the executable"), "{e}");
        let beside = t.join("share/successrl").display().to_string();
        assert!(e.contains(HOME_PYTHON) && e.contains(&beside), "{e}");
    }
}
