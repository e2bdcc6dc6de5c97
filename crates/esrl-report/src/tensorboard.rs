//! TensorBoard event files: scalars a run writes while it trains, for `tensorboard --logdir`.
//!
//! The format is TensorFlow's: a file of TFRecord records (a little-endian `u64` length, its
//! masked CRC-32C, the payload, the payload's masked CRC-32C), each payload one `Event`
//! protocol buffer. The first event names the file version; every later one carries a
//! `Summary` of `simple_value` scalars at a step (here: the training episode). Only the few
//! protobuf fields these events use are encoded and read back, by hand.
//!
//! A run's event stream is appended to while it trains and flushed before every checkpoint,
//! so that a resumed run can cut it back to the checkpoint's episode ([`EventWriter::resume`])
//! and go on without duplicate steps. Wall times make the file a log, not a result: two runs
//! of one seed hold the same steps, tags and values, not the same bytes.

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// The event file's name in a run directory (TensorBoard reads every file whose name holds
/// `tfevents`).
pub use esrl_io::rundir::EVENTS_FILE;

/// Tags under this prefix are the final check's measures: written again whenever a run
/// completes, so a resumed run drops them first.
pub const CHECK_PREFIX: &str = "check/";

/// CRC-32C (Castagnoli), reflected polynomial 0x82F63B78.
fn crc32c(data: &[u8]) -> u32 {
    const TABLE: [u32; 256] = {
        let mut t = [0u32; 256];
        let mut i = 0;
        while i < 256 {
            let mut c = i as u32;
            let mut k = 0;
            while k < 8 {
                c = if c & 1 != 0 { 0x82F6_3B78 ^ (c >> 1) } else { c >> 1 };
                k += 1;
            }
            t[i] = c;
            i += 1;
        }
        t
    };
    let mut c = !0u32;
    for &b in data {
        c = TABLE[((c ^ b as u32) & 0xff) as usize] ^ (c >> 8);
    }
    !c
}

/// TFRecord's masked CRC: rotated right by 15 bits plus a constant.
fn masked_crc(data: &[u8]) -> u32 {
    crc32c(data).rotate_right(15).wrapping_add(0xa282_ead8)
}

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn bytes_field(out: &mut Vec<u8>, field: u32, data: &[u8]) {
    varint(out, u64::from(field << 3 | 2));
    varint(out, data.len() as u64);
    out.extend_from_slice(data);
}

/// An `Event` payload: wall time (field 1), step (2), and a file version (3) or a summary (5).
fn event(wall_time: f64, step: u64, file_version: Option<&str>, scalars: &[(&str, f64)]) -> Vec<u8> {
    let mut e = Vec::with_capacity(16 + scalars.len() * 32);
    e.push(1 << 3 | 1);
    e.extend_from_slice(&wall_time.to_le_bytes());
    e.push(2 << 3);
    varint(&mut e, step);
    if let Some(v) = file_version {
        bytes_field(&mut e, 3, v.as_bytes());
    }
    if !scalars.is_empty() {
        let mut summary = Vec::new();
        for (tag, value) in scalars {
            // Summary.Value: tag (1), simple_value (2, a 32-bit float).
            let mut v = Vec::with_capacity(tag.len() + 8);
            bytes_field(&mut v, 1, tag.as_bytes());
            v.push(2 << 3 | 5);
            v.extend_from_slice(&(*value as f32).to_le_bytes());
            bytes_field(&mut summary, 1, &v);
        }
        bytes_field(&mut e, 5, &summary);
    }
    e
}

/// One TFRecord around `payload`.
fn record(payload: &[u8]) -> Vec<u8> {
    let len = (payload.len() as u64).to_le_bytes();
    let mut r = Vec::with_capacity(payload.len() + 16);
    r.extend_from_slice(&len);
    r.extend_from_slice(&masked_crc(&len).to_le_bytes());
    r.extend_from_slice(payload);
    r.extend_from_slice(&masked_crc(payload).to_le_bytes());
    r
}

/// What [`read_events`] gives of one event: its step and its scalars.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    /// Seconds since the Unix epoch when it was written.
    pub wall_time: f64,
    /// The step (for esrl's runs, the training episode).
    pub step: u64,
    /// The file version, for the first event.
    pub file_version: Option<String>,
    /// `(tag, value)` of every scalar.
    pub scalars: Vec<(String, f32)>,
}

/// A protobuf reader over the fields these events use.
struct Fields<'a>(&'a [u8]);

/// One field's value: a varint, 64 or 32 fixed bits, or a length-delimited slice.
enum Value<'a> {
    Varint(u64),
    Fixed64(u64),
    Fixed32(u32),
    Bytes(&'a [u8]),
}

impl<'a> Fields<'a> {
    fn read_varint(&mut self) -> Option<u64> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let (&b, rest) = self.0.split_first()?;
            self.0 = rest;
            v |= u64::from(b & 0x7f) << shift;
            if b < 0x80 {
                return Some(v);
            }
        }
        None
    }

    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        (self.0.len() >= n).then(|| {
            let (a, b) = self.0.split_at(n);
            self.0 = b;
            a
        })
    }

    /// The next `(field number, value)`, `Some(None)` at the end, `None` if malformed.
    fn next_field(&mut self) -> Option<Option<(u64, Value<'a>)>> {
        if self.0.is_empty() {
            return Some(None);
        }
        let key = self.read_varint()?;
        let value = match key & 7 {
            0 => Value::Varint(self.read_varint()?),
            1 => Value::Fixed64(u64::from_le_bytes(self.take(8)?.try_into().ok()?)),
            2 => {
                let n = usize::try_from(self.read_varint()?).ok()?;
                Value::Bytes(self.take(n)?)
            }
            5 => Value::Fixed32(u32::from_le_bytes(self.take(4)?.try_into().ok()?)),
            _ => return None,
        };
        Some(Some((key >> 3, value)))
    }
}

/// Decodes one `Event` payload (the fields esrl writes; others are skipped).
fn decode_event(payload: &[u8]) -> Option<Event> {
    let mut e = Event { wall_time: f64::NAN, step: 0, file_version: None, scalars: Vec::new() };
    let mut f = Fields(payload);
    while let Some((field, value)) = f.next_field()? {
        match (field, value) {
            (1, Value::Fixed64(t)) => e.wall_time = f64::from_bits(t),
            (2, Value::Varint(s)) => e.step = s,
            (3, Value::Bytes(b)) => e.file_version = Some(String::from_utf8_lossy(b).into_owned()),
            (5, Value::Bytes(summary)) => {
                let mut s = Fields(summary);
                while let Some((field, value)) = s.next_field()? {
                    let (1, Value::Bytes(v)) = (field, value) else { continue };
                    let (mut tag, mut val) = (String::new(), f32::NAN);
                    let mut vf = Fields(v);
                    while let Some((field, value)) = vf.next_field()? {
                        match (field, value) {
                            (1, Value::Bytes(t)) => tag = String::from_utf8_lossy(t).into_owned(),
                            (2, Value::Fixed32(x)) => val = f32::from_bits(x),
                            _ => {}
                        }
                    }
                    e.scalars.push((tag, val));
                }
            }
            _ => {}
        }
    }
    Some(e)
}

/// The events of `bytes` that are whole and intact, each with the offset just past it. A
/// record cut short or failing its checksums ends the list (a write a kill interrupted).
fn intact_events(bytes: &[u8]) -> Vec<(Event, usize)> {
    let mut out = Vec::new();
    let mut at = 0usize;
    while bytes.len() - at >= 12 {
        let len_bytes = &bytes[at..at + 8];
        let crc = u32::from_le_bytes(bytes[at + 8..at + 12].try_into().expect("4 bytes"));
        if crc != masked_crc(len_bytes) {
            break;
        }
        let Ok(len) = usize::try_from(u64::from_le_bytes(len_bytes.try_into().expect("8 bytes"))) else { break };
        let Some(end) = (at + 12).checked_add(len).and_then(|e| e.checked_add(4)).filter(|&e| e <= bytes.len()) else {
            break;
        };
        let payload = &bytes[at + 12..end - 4];
        if u32::from_le_bytes(bytes[end - 4..end].try_into().expect("4 bytes")) != masked_crc(payload) {
            break;
        }
        let Some(event) = decode_event(payload) else { break };
        out.push((event, end));
        at = end;
    }
    out
}

/// Reads the intact events of an event file, in order.
pub fn read_events(path: &Path) -> std::io::Result<Vec<Event>> {
    Ok(intact_events(&std::fs::read(path)?).into_iter().map(|(e, _)| e).collect())
}

/// Appends events to a run's event file.
pub struct EventWriter {
    path: PathBuf,
    out: BufWriter<File>,
    afresh: bool,
}

fn now() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64())
}

impl EventWriter {
    /// A new event file at `path` (replacing any), with its file-version event.
    pub fn create(path: &Path) -> std::io::Result<Self> {
        let file = File::create(path)?;
        let mut w = EventWriter { path: path.to_path_buf(), out: BufWriter::new(file), afresh: true };
        w.out.write_all(&record(&event(now(), 0, Some("brain.Event:2"), &[])))?;
        w.flush()?;
        Ok(w)
    }

    /// The event file of a run resumed at `episode`: the events up to that episode are kept
    /// (but the final check's, which completing writes again), the rest are cut off, and
    /// writing goes on from there. A missing or unreadable file starts afresh.
    pub fn resume(path: &Path, episode: u64) -> std::io::Result<Self> {
        let bytes = match File::open(path) {
            Ok(mut f) => {
                let mut b = Vec::new();
                f.read_to_end(&mut b)?;
                b
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Self::create(path),
            Err(e) => return Err(e),
        };
        let events = intact_events(&bytes);
        if events.first().is_none_or(|(e, _)| e.file_version.is_none()) {
            return Self::create(path);
        }
        let keep = |e: &Event| e.step <= episode && !e.scalars.iter().any(|(t, _)| t.starts_with(CHECK_PREFIX));
        let cut = events.iter().take_while(|(e, _)| keep(e)).last().map_or(0, |(_, end)| *end);
        let mut file = OpenOptions::new().write(true).open(path)?;
        file.set_len(cut as u64)?;
        file.seek(SeekFrom::End(0))?;
        Ok(EventWriter { path: path.to_path_buf(), out: BufWriter::new(file), afresh: false })
    }

    /// Appends one event of `scalars` at `step` (non-finite values are left out).
    pub fn scalars(&mut self, step: u64, scalars: &[(&str, f64)]) -> std::io::Result<()> {
        let finite: Vec<(&str, f64)> = scalars.iter().copied().filter(|(_, v)| v.is_finite()).collect();
        if finite.is_empty() {
            return Ok(());
        }
        self.out.write_all(&record(&event(now(), step, None, &finite)))
    }

    /// Whether the file was started anew (by [`EventWriter::create`], or by a resume that
    /// found no readable stream): the caller may write the earlier steps again.
    pub fn afresh(&self) -> bool {
        self.afresh
    }

    /// Writes what is buffered to the file.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32c_matches_the_standard_check_value() {
        // The CRC-32C catalogue's check value for "123456789", and RFC 3720's 32 zero bytes.
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
        assert_eq!(crc32c(&[0u8; 32]), 0x8A91_36AA);
    }

    #[test]
    fn an_event_encodes_as_protobuf_does() {
        // Hand-encoded: wall_time 1.5 (field 1, fixed64), step 300 (field 2, varint 0xAC 0x02),
        // summary (field 5, 10 bytes) holding one value (field 1, 8 bytes): tag "a" (field 1),
        // simple_value 2.0 (field 2, fixed32).
        let e = event(1.5, 300, None, &[("a", 2.0)]);
        let mut want = vec![0x09];
        want.extend_from_slice(&1.5f64.to_le_bytes());
        want.extend_from_slice(&[0x10, 0xAC, 0x02, 0x2A, 0x0A, 0x0A, 0x08, 0x0A, 0x01, b'a', 0x15]);
        want.extend_from_slice(&2.0f32.to_le_bytes());
        assert_eq!(e, want);
        let back = decode_event(&e).unwrap();
        assert_eq!(back, Event { wall_time: 1.5, step: 300, file_version: None, scalars: vec![("a".into(), 2.0)] });
    }

    #[test]
    fn resume_cuts_back_to_the_episode_and_drops_a_torn_tail() {
        let dir = std::env::temp_dir().join(format!("esrl-tb-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(EVENTS_FILE);
        let mut w = EventWriter::create(&path).unwrap();
        for step in [100, 200, 300] {
            w.scalars(step, &[("train/return", step as f64), ("train/loss", f64::NAN)]).unwrap();
        }
        w.scalars(300, &[("check/goal", 0.5)]).unwrap();
        w.flush().unwrap();
        drop(w);
        // A torn last record (a kill in the middle of a write).
        let mut bytes = std::fs::read(&path).unwrap();
        bytes.extend_from_slice(&record(&event(0.0, 400, None, &[("train/return", 4.0)]))[..20]);
        std::fs::write(&path, &bytes).unwrap();
        let mut w = EventWriter::resume(&path, 200).unwrap();
        w.scalars(300, &[("train/return", 301.0)]).unwrap();
        w.flush().unwrap();
        let events = read_events(&path).unwrap();
        let steps: Vec<u64> = events.iter().map(|e| e.step).collect();
        assert_eq!(steps, [0, 100, 200, 300]);
        assert_eq!(events[0].file_version.as_deref(), Some("brain.Event:2"));
        assert_eq!(events[1].scalars, [("train/return".to_string(), 100.0)]);
        assert_eq!(events[3].scalars, [("train/return".to_string(), 301.0)]);
        // Completing again drops the final check's events, whatever their step.
        drop(w);
        let mut w = EventWriter::resume(&path, 300).unwrap();
        w.scalars(300, &[("check/goal", 0.25)]).unwrap();
        w.flush().unwrap();
        drop(w);
        let events = read_events(&path).unwrap();
        assert_eq!(events.len(), 5);
        assert_eq!(events[4].scalars, [("check/goal".to_string(), 0.25)]);
        let w = EventWriter::resume(&path, 300).unwrap();
        drop(w);
        let events = read_events(&path).unwrap();
        assert_eq!(events.len(), 4, "{events:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
