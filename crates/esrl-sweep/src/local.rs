//! The local executor: runs tasks as child processes, at most N at a time, each with its
//! stderr appended to its log and its stdout read for `progress EPISODE TOTAL` lines.
//!
//! Children run in process groups of their own, so a Ctrl-C at the terminal reaches only
//! the executor, which decides: at the first interrupt it starts no new task and sends each
//! running child one SIGTERM (the child saves a checkpoint at its next episode and exits);
//! at the second it kills them (what they saved stays resumable).

use std::io::{BufRead, BufReader, Write};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

/// One task: a command and the log its stderr goes to.
#[derive(Debug)]
pub struct Task {
    /// The caller's index of the task.
    pub index: usize,
    /// The command (stdout and stderr are set by the executor).
    pub command: Command,
    /// The log file (appended to).
    pub log: PathBuf,
    /// A header line written to the log before the task starts.
    pub header: String,
}

/// How a task's process ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Ended {
    /// Exit status (0 is success).
    Exit(i32),
    /// Killed by a signal.
    Signal(i32),
    /// It could not be started.
    NotStarted(String),
    /// It started, but waiting for it failed (it is no longer watched).
    Lost(String),
}

/// What the executor reports.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Event {
    /// A task's process started.
    Started(usize),
    /// A task reported progress.
    Progress {
        /// The task.
        index: usize,
        /// Episodes done.
        episode: u64,
        /// Episodes in all.
        total: u64,
    },
    /// A task's process ended.
    Ended(usize, Ended),
}

/// Parses a `progress EPISODE TOTAL` line.
pub fn parse_progress(line: &str) -> Option<(u64, u64)> {
    let mut it = line.split_whitespace();
    if it.next()? != "progress" {
        return None;
    }
    let episode = it.next()?.parse().ok()?;
    let total = it.next()?.parse().ok()?;
    Some((episode, total))
}

struct Running {
    index: usize,
    child: Child,
    terminated: bool,
}

/// What the stdout readers send: an event, or the end of a child's stdout.
enum Msg {
    Event(Event),
    Eof(usize),
}

fn start(task: Task, tx: &mpsc::Sender<Msg>) -> Result<Running, String> {
    let Task { index, mut command, log, header } = task;
    if let Some(dir) = log.parent() {
        std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    }
    let mut file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log)
        .map_err(|e| format!("cannot open log {}: {e}", log.display()))?;
    writeln!(file, "{header}").map_err(|e| format!("cannot write log {}: {e}", log.display()))?;
    command.stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::from(file)).process_group(0);
    let mut child = command.spawn().map_err(|e| format!("cannot start {:?}: {e}", command.get_program()))?;
    let stdout = child.stdout.take().expect("stdout is piped");
    let tx = tx.clone();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            let Ok(line) = line else { break };
            if let Some((episode, total)) = parse_progress(&line) {
                if tx.send(Msg::Event(Event::Progress { index, episode, total })).is_err() {
                    return;
                }
            }
        }
        let _ = tx.send(Msg::Eof(index));
    });
    Ok(Running { index, child, terminated: false })
}

fn signal(child: &Child, sig: rustix::process::Signal) {
    if let Some(pid) = rustix::process::Pid::from_raw(child.id() as i32) {
        let _ = rustix::process::kill_process(pid, sig);
    }
}

/// Passes an event on, or notes the end of a child's stdout.
fn forward(m: Msg, eof: &mut Vec<usize>, on_event: &mut impl FnMut(Event)) {
    match m {
        Msg::Event(e) => on_event(e),
        Msg::Eof(i) => eof.push(i),
    }
}

/// Runs `tasks` in order, at most `jobs` at a time, until all ended or `interrupts()` (the
/// number of interrupts received so far) is nonzero: then no new task starts, running ones
/// get SIGTERM, and at two interrupts they are killed. Every event goes to `on_event`.
pub fn run(jobs: usize, tasks: Vec<Task>, interrupts: &dyn Fn() -> usize, mut on_event: impl FnMut(Event)) {
    let (tx, rx) = mpsc::channel();
    let mut queue = tasks.into_iter();
    let mut running: Vec<Running> = Vec::new();
    let mut killed = false;
    let mut eof: Vec<usize> = Vec::new();
    loop {
        let stop = interrupts();
        while stop == 0 && running.len() < jobs.max(1) {
            let Some(task) = queue.next() else { break };
            let index = task.index;
            match start(task, &tx) {
                Ok(r) => {
                    on_event(Event::Started(index));
                    running.push(r);
                }
                Err(e) => on_event(Event::Ended(index, Ended::NotStarted(e))),
            }
        }
        if running.is_empty() {
            break;
        }
        if stop >= 1 {
            for r in running.iter_mut().filter(|r| !r.terminated) {
                signal(&r.child, rustix::process::Signal::TERM);
                r.terminated = true;
            }
        }
        if stop >= 2 && !killed {
            for r in &mut running {
                let _ = r.child.kill();
            }
            killed = true;
        }
        if let Ok(m) = rx.recv_timeout(Duration::from_millis(50)) {
            forward(m, &mut eof, &mut on_event);
            while let Ok(m) = rx.try_recv() {
                forward(m, &mut eof, &mut on_event);
            }
        }
        let mut i = 0;
        while i < running.len() {
            match running[i].child.try_wait() {
                Ok(Some(status)) => {
                    let r = running.swap_remove(i);
                    // Every progress line the child wrote comes before its end: wait for the
                    // end of its stdout (at most a second: a grandchild may hold the pipe).
                    let deadline = std::time::Instant::now() + Duration::from_secs(1);
                    while !eof.contains(&r.index) {
                        let left = deadline.saturating_duration_since(std::time::Instant::now());
                        match rx.recv_timeout(left) {
                            Ok(m) => forward(m, &mut eof, &mut on_event),
                            Err(_) => break,
                        }
                    }
                    eof.retain(|&x| x != r.index);
                    let ended = match (status.code(), status.signal()) {
                        (Some(c), _) => Ended::Exit(c),
                        (None, Some(s)) => Ended::Signal(s),
                        _ => Ended::Exit(-1),
                    };
                    on_event(Event::Ended(r.index, ended));
                }
                Ok(None) => i += 1,
                Err(e) => {
                    let r = running.swap_remove(i);
                    on_event(Event::Ended(r.index, Ended::Lost(format!("cannot wait for it: {e}"))));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    fn sh(index: usize, script: &str, log: &std::path::Path) -> Task {
        let mut command = Command::new("sh");
        command.arg("-c").arg(script);
        Task { index, command, log: log.to_path_buf(), header: format!("task {index}") }
    }

    #[test]
    fn runs_every_task_at_most_jobs_at_a_time_and_reports_how_each_ended() {
        let dir = std::env::temp_dir().join(format!("esrl-pool-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let marker = dir.join("concurrent");
        // Each task counts itself in and out of a directory; more than 2 at once fails it.
        let script = |n: usize| {
            format!(
                "mkdir -p {m}; touch {m}/$$; c=$(ls {m} | wc -l); echo progress 1 2; sleep 0.2; echo progress 2 2; rm {m}/$$; echo oops >&2; [ $c -le 2 ] || exit 9; exit {n}",
                m = marker.display()
            )
        };
        let tasks: Vec<Task> =
            (0..5).map(|i| sh(i, &script(if i == 3 { 4 } else { 0 }), &dir.join(format!("{i}.log")))).collect();
        let mut events = Vec::new();
        run(2, tasks, &|| 0, |e| events.push(e));
        let ended: Vec<(usize, Ended)> = events
            .iter()
            .filter_map(|e| if let Event::Ended(i, x) = e { Some((*i, x.clone())) } else { None })
            .collect();
        assert_eq!(ended.len(), 5);
        for (i, x) in &ended {
            assert_eq!(*x, Ended::Exit(if *i == 3 { 4 } else { 0 }), "task {i}");
        }
        let progress = events.iter().filter(|e| matches!(e, Event::Progress { episode: 2, total: 2, .. })).count();
        assert_eq!(progress, 5);
        let log = std::fs::read_to_string(dir.join("3.log")).unwrap();
        assert_eq!(log, "task 3\noops\n");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn an_interrupt_starts_nothing_new_and_terminates_the_running() {
        let dir = std::env::temp_dir().join(format!("esrl-pool-int-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let count = AtomicUsize::new(0);
        let tasks: Vec<Task> = (0..4)
            .map(|i| sh(i, "trap 'exit 130' TERM; echo progress 0 1; sleep 5 & wait", &dir.join("log")))
            .collect();
        let mut events = Vec::new();
        let t = std::time::Instant::now();
        run(2, tasks, &|| count.load(Ordering::Relaxed), |e| {
            if matches!(e, Event::Progress { .. }) {
                count.store(1, Ordering::Relaxed);
            }
            events.push(e);
        });
        assert!(t.elapsed() < Duration::from_secs(4), "the running tasks were not stopped");
        let started = events.iter().filter(|e| matches!(e, Event::Started(_))).count();
        assert!(started <= 2, "{events:?}");
        assert!(events.iter().any(|e| matches!(e, Event::Ended(_, Ended::Exit(130)))), "{events:?}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn progress_lines() {
        assert_eq!(parse_progress("progress 5 10"), Some((5, 10)));
        assert_eq!(parse_progress("progress x 10"), None);
        assert_eq!(parse_progress("hello"), None);
    }
}
