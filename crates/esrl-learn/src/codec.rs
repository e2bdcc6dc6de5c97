//! A tiny little-endian binary codec for checkpoints (no dependency, exact round trips).

/// Why a checkpoint cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// The bytes end early.
    #[error("checkpoint is truncated (ends inside `{0}`); it was not written completely, use an earlier one")]
    Truncated(&'static str),
    /// Wrong file kind or version.
    #[error("not an esrl checkpoint of this version: {0}")]
    Format(String),
    /// The checkpoint belongs to another configuration.
    #[error("checkpoint does not match the run: {0}")]
    Mismatch(String),
    /// The bytes were changed after writing (checksum) or hold values no run can produce.
    #[error("checkpoint is damaged: {0}")]
    Corrupt(String),
}

/// Appends values to a byte vector.
#[derive(Default, Debug)]
pub struct Writer {
    /// The bytes written so far.
    pub buf: Vec<u8>,
}

impl Writer {
    /// One byte.
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    /// A u32.
    pub fn u32(&mut self, v: u32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// A u64.
    pub fn u64(&mut self, v: u64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// An f32 (bit-exact).
    pub fn f32(&mut self, v: f32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// An f64 (bit-exact).
    pub fn f64(&mut self, v: f64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// A length-prefixed f32 slice.
    pub fn f32s(&mut self, v: &[f32]) {
        self.u64(v.len() as u64);
        for &x in v {
            self.f32(x);
        }
    }
    /// A length-prefixed f64 slice.
    pub fn f64s(&mut self, v: &[f64]) {
        self.u64(v.len() as u64);
        for &x in v {
            self.f64(x);
        }
    }
    /// A length-prefixed u64 slice.
    pub fn u64s(&mut self, v: &[u64]) {
        self.u64(v.len() as u64);
        for &x in v {
            self.u64(x);
        }
    }
    /// A length-prefixed byte string.
    pub fn bytes(&mut self, v: &[u8]) {
        self.u64(v.len() as u64);
        self.buf.extend_from_slice(v);
    }
    /// A length-prefixed UTF-8 string.
    pub fn str(&mut self, v: &str) {
        self.bytes(v.as_bytes());
    }
}

/// Reads values written by [`Writer`], in the same order.
#[derive(Debug)]
pub struct Reader<'a> {
    buf: &'a [u8],
    version: u32,
}

impl<'a> Reader<'a> {
    /// Reads from `buf`.
    pub fn new(buf: &'a [u8]) -> Self {
        Reader { buf, version: u32::MAX }
    }
    /// A reader of a file of format `version` (older formats lack later fields).
    pub fn with_version(buf: &'a [u8], version: u32) -> Self {
        Reader { buf, version }
    }
    /// The format version being read (`u32::MAX`: the current one).
    pub fn version(&self) -> u32 {
        self.version
    }
    /// `n` raw bytes.
    pub fn take(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], CheckpointError> {
        if self.buf.len() < n {
            return Err(CheckpointError::Truncated(what));
        }
        let (a, b) = self.buf.split_at(n);
        self.buf = b;
        Ok(a)
    }
    /// One byte.
    pub fn u8(&mut self, what: &'static str) -> Result<u8, CheckpointError> {
        Ok(self.take(1, what)?[0])
    }
    /// A u32.
    pub fn u32(&mut self, what: &'static str) -> Result<u32, CheckpointError> {
        Ok(u32::from_le_bytes(self.take(4, what)?.try_into().expect("4 bytes")))
    }
    /// A u64.
    pub fn u64(&mut self, what: &'static str) -> Result<u64, CheckpointError> {
        Ok(u64::from_le_bytes(self.take(8, what)?.try_into().expect("8 bytes")))
    }
    /// An f32.
    pub fn f32(&mut self, what: &'static str) -> Result<f32, CheckpointError> {
        Ok(f32::from_le_bytes(self.take(4, what)?.try_into().expect("4 bytes")))
    }
    /// An f64.
    pub fn f64(&mut self, what: &'static str) -> Result<f64, CheckpointError> {
        Ok(f64::from_le_bytes(self.take(8, what)?.try_into().expect("8 bytes")))
    }
    fn len(&mut self, elem: usize, what: &'static str) -> Result<usize, CheckpointError> {
        let n = self.u64(what)? as usize;
        if n.checked_mul(elem).is_none_or(|b| b > self.buf.len()) {
            return Err(CheckpointError::Truncated(what));
        }
        Ok(n)
    }
    /// A length-prefixed f32 slice.
    pub fn f32s(&mut self, what: &'static str) -> Result<Vec<f32>, CheckpointError> {
        let n = self.len(4, what)?;
        (0..n).map(|_| self.f32(what)).collect()
    }
    /// A length-prefixed f64 slice.
    pub fn f64s(&mut self, what: &'static str) -> Result<Vec<f64>, CheckpointError> {
        let n = self.len(8, what)?;
        (0..n).map(|_| self.f64(what)).collect()
    }
    /// A length-prefixed u64 slice.
    pub fn u64s(&mut self, what: &'static str) -> Result<Vec<u64>, CheckpointError> {
        let n = self.len(8, what)?;
        (0..n).map(|_| self.u64(what)).collect()
    }
    /// A length-prefixed byte string.
    pub fn bytes(&mut self, what: &'static str) -> Result<&'a [u8], CheckpointError> {
        let n = self.len(1, what)?;
        self.take(n, what)
    }
    /// A length-prefixed UTF-8 string.
    pub fn str(&mut self, what: &'static str) -> Result<String, CheckpointError> {
        String::from_utf8(self.bytes(what)?.to_vec())
            .map_err(|_| CheckpointError::Format(format!("{what} is not UTF-8")))
    }
    /// Bytes not read yet.
    pub fn remaining(&self) -> usize {
        self.buf.len()
    }
    /// Whether everything was read.
    pub fn is_empty(&self) -> bool {
        self.buf.is_empty()
    }
}

/// Writes a generator's state.
pub fn write_rng(w: &mut Writer, r: &esrl_env::Rng) {
    for v in r.state() {
        w.u64(v);
    }
}

/// Reads a generator's state.
pub fn read_rng(r: &mut Reader) -> Result<esrl_env::Rng, CheckpointError> {
    let s = [r.u64("rng")?, r.u64("rng")?, r.u64("rng")?, r.u64("rng")?];
    if s == [0; 4] {
        return Err(CheckpointError::Format("an RNG state is all zero".into()));
    }
    Ok(esrl_env::Rng::from_state(s))
}
