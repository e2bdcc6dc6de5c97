//! Ctrl-C and SIGTERM as a request to stop cleanly, and commands that end with an exit
//! status of their own.
//!
//! A command that trains in this process ([`install`]) gets a flag that training polls after
//! each episode: the first signal saves a checkpoint and ends with status 130; a second one
//! ends the process at once (what was saved stays resumable). The sweep executor
//! ([`install_counting`]) counts signals instead and passes them on to its children.

use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, OnceLock};

/// Exit status of a command stopped by an interrupt (128 + SIGINT, the shell's convention).
pub const EXIT_INTERRUPTED: i32 = 130;

static FLAG: OnceLock<Arc<AtomicBool>> = OnceLock::new();
static COUNT: AtomicUsize = AtomicUsize::new(0);

static EMBEDDED: AtomicBool = AtomicBool::new(false);

/// Inside a host: a stop it reported through its poll (or [`request`]ed), until the next
/// embedded command starts.
static HOST_STOP: AtomicBool = AtomicBool::new(false);

/// Inside a host: how it tells that its user asked to stop (the Python package: a pending
/// KeyboardInterrupt); [`requested`] asks at most every [`HOST_POLL_EVERY`].
static HOST_POLL: OnceLock<fn() -> bool> = OnceLock::new();

/// When the host was last asked, in nanoseconds since [`start`].
static HOST_POLLED: AtomicU64 = AtomicU64::new(0);

/// How often a host is asked whether to stop.
const HOST_POLL_EVERY: std::time::Duration = std::time::Duration::from_millis(100);

fn start() -> std::time::Instant {
    static START: OnceLock<std::time::Instant> = OnceLock::new();
    *START.get_or_init(std::time::Instant::now)
}

/// Inside another program (the Python package): leave its signal handling alone, so
/// [`install`] installs nothing and a Ctrl-C is the host's to handle. `poll` says whether the
/// host's user asked to stop; training polls it as it would the flag. Call it before each
/// embedded command: an earlier command's stop is forgotten.
pub fn embed(poll: fn() -> bool) {
    EMBEDDED.store(true, Ordering::Relaxed);
    let _ = HOST_POLL.set(poll);
    HOST_STOP.store(false, Ordering::Relaxed);
    HOST_POLLED.store(0, Ordering::Relaxed);
}

/// Whether esrl runs inside another program ([`embed`]), where a Ctrl-C does not end the
/// process and long work must poll [`requested`].
pub fn embedded() -> bool {
    EMBEDDED.load(Ordering::Relaxed)
}

/// Installs the flag handlers (once); a failure to install leaves the default behaviour.
pub fn install() {
    if EMBEDDED.load(Ordering::Relaxed) {
        return;
    }
    FLAG.get_or_init(|| {
        let flag = Arc::new(AtomicBool::new(false));
        for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            // A second signal, with the flag already set, terminates as if unhandled.
            let _ = signal_hook::flag::register_conditional_default(sig, Arc::clone(&flag));
            let _ = signal_hook::flag::register(sig, Arc::clone(&flag));
        }
        flag
    });
}

/// Whether a stop was requested (after [`install`], or inside a host that reports one).
pub fn requested() -> bool {
    if FLAG.get().is_some_and(|f| f.load(Ordering::Relaxed)) || HOST_STOP.load(Ordering::Relaxed) {
        return true;
    }
    let Some(poll) = HOST_POLL.get().filter(|_| EMBEDDED.load(Ordering::Relaxed)) else { return false };
    let now = start().elapsed().as_nanos() as u64;
    if now.saturating_sub(HOST_POLLED.load(Ordering::Relaxed)) < HOST_POLL_EVERY.as_nanos() as u64 {
        return false;
    }
    HOST_POLLED.store(now, Ordering::Relaxed);
    if poll() {
        HOST_STOP.store(true, Ordering::Relaxed);
    }
    HOST_STOP.load(Ordering::Relaxed)
}

/// Requests a stop as a signal would (after [`install`]): a sweep task whose executor
/// died stops this way.
pub fn request() {
    if let Some(f) = FLAG.get() {
        f.store(true, Ordering::Relaxed);
    }
    if EMBEDDED.load(Ordering::Relaxed) {
        HOST_STOP.store(true, Ordering::Relaxed);
    }
}

/// Counts SIGINT and SIGTERM from now on (the process no longer ends on them); inside
/// another program ([`embed`]) nothing is installed and nothing counted.
pub fn install_counting() {
    if EMBEDDED.load(Ordering::Relaxed) {
        return;
    }
    static STARTED: OnceLock<()> = OnceLock::new();
    STARTED.get_or_init(|| {
        if let Ok(mut signals) =
            signal_hook::iterator::Signals::new([signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM])
        {
            std::thread::spawn(move || {
                for _ in signals.forever() {
                    COUNT.fetch_add(1, Ordering::Relaxed);
                }
            });
        }
    });
}

/// Signals counted since [`install_counting`].
pub fn count() -> usize {
    COUNT.load(Ordering::Relaxed)
}

/// The error of a command that ends with its own exit status; `main` prints the message
/// (without "error:") and exits with `code`.
#[derive(Debug)]
pub struct Exit {
    /// Exit status.
    pub code: i32,
    /// What to tell the user.
    pub message: String,
}

impl Exit {
    /// An interrupted command ([`EXIT_INTERRUPTED`]).
    pub fn interrupted(message: String) -> anyhow::Error {
        Exit { code: EXIT_INTERRUPTED, message }.into()
    }
}

impl std::fmt::Display for Exit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for Exit {}

/// Runs `work` on a thread of its own while this thread asks `poll` every `every` whether to
/// stop; the first yes sets `stop`, which `work` must obey, and `poll` is not asked again.
/// For hosts whose stop request can only be seen from the calling thread (Python runs its
/// signal handlers on its main thread). `Err` if the worker panicked.
pub fn beside<T: Send>(
    every: std::time::Duration,
    stop: &AtomicBool,
    mut poll: impl FnMut() -> bool,
    work: impl FnOnce() -> T + Send,
) -> std::thread::Result<T> {
    std::thread::scope(|s| {
        let (done_tx, done_rx) = std::sync::mpsc::channel::<()>();
        let worker = s.spawn(move || {
            let out = work();
            let _ = done_tx.send(());
            out
        });
        let mut asked = false;
        while let Err(std::sync::mpsc::RecvTimeoutError::Timeout) = done_rx.recv_timeout(every) {
            if !asked && poll() {
                asked = true;
                stop.store(true, Ordering::Relaxed);
            }
        }
        worker.join()
    })
}
