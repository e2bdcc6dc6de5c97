//! How long work reports on itself: the command line draws progress bars and prints notes,
//! the Python package and nested work stay silent. Work calls an [`Observer`]; it never
//! prints.

/// Receives the progress and the notes of long work. Every method has a silent default.
pub trait Observer: Sync {
    /// Work over `total` units (regions, runs, ...) starts; `what` labels it.
    fn start(&self, _what: &str, _total: u64) {}
    /// One more unit is done.
    fn advance(&self) {}
    /// The work's total changed (units taken off that will not be done here).
    fn total(&self, _total: u64) {}
    /// `done` units are done in all, with a short status (`""` for none).
    fn progress(&self, _done: u64, _status: &str) {}
    /// A line of progress detail (a stage's result): shown where progress is shown.
    fn detail(&self, _text: &str) {}
    /// The work of the last [`Observer::start`] ended (done, failed or stopped).
    fn finish(&self) {}
    /// Something a person should read (a skipped step, a fallback): one line, no prefix.
    fn note(&self, _text: &str) {}
}

/// An observer that reports nothing.
pub struct Silent;

impl Observer for Silent {}

/// Passes on the notes of another observer and nothing else (the check after training shows
/// no progress bar of its own).
pub struct NotesOnly<'a>(pub &'a dyn Observer);

impl Observer for NotesOnly<'_> {
    fn note(&self, text: &str) {
        self.0.note(text);
    }
}
