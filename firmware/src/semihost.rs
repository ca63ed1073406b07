//! Host files over ARM semihosting (QEMU `-semihosting-config enable=on`).

use cortex_m_semihosting::{nr, syscall};

/// An open host file.
pub struct HostFile(usize);

/// Why a host file operation failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HostError {
    /// The file could not be opened.
    Open,
    /// The file ended before the requested bytes.
    ShortRead,
}

impl HostFile {
    /// Opens `path` (NUL-terminated) for binary reading.
    pub fn open(path: &[u8]) -> Result<HostFile, HostError> {
        if path.last() != Some(&0) {
            return Err(HostError::Open);
        }
        // SAFETY: the pointer and length describe a live, NUL-terminated buffer; mode 1 is "rb".
        let handle = unsafe { syscall!(OPEN, path.as_ptr(), nr::open::R_BINARY, path.len() - 1) };
        if handle == usize::MAX {
            Err(HostError::Open)
        } else {
            Ok(HostFile(handle))
        }
    }

    /// Fills `buf` completely from the file.
    pub fn read_exact(&mut self, buf: &mut [u8]) -> Result<(), HostError> {
        // SAFETY: `buf` is a live, writable buffer of `buf.len()` bytes for the duration of the call.
        let left = unsafe { syscall!(READ, self.0, buf.as_mut_ptr(), buf.len()) };
        if left == 0 {
            Ok(())
        } else {
            Err(HostError::ShortRead)
        }
    }
}

impl Drop for HostFile {
    fn drop(&mut self) {
        // SAFETY: the handle came from a successful OPEN and is closed once.
        unsafe {
            syscall!(CLOSE, self.0);
        }
    }
}
