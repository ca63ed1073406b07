//! CRC-32 (IEEE 802.3, the one of zip, PNG and Ethernet), table driven, `no_std`.
//!
//! Parameters: reflected polynomial `0xEDB88320` (`0x04C11DB7` bit-reversed),
//! initial value `0xFFFFFFFF`, input and output reflected, final XOR
//! `0xFFFFFFFF`. The check value of the ASCII bytes `"123456789"` is
//! `0xCBF43926`.
//!
//! The 256-entry table is computed at compile time. It is shared by every file
//! format of the project that ends in a CRC-32 (the CAT model blobs, the
//! tracker's map file).
//!
//! ```
//! use cat_int8::crc32::{crc32, Crc32};
//! assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
//! let mut c = Crc32::new();
//! c.update(b"1234");
//! c.update(b"56789");
//! assert_eq!(c.finish(), 0xCBF4_3926);
//! ```

/// The reflected IEEE polynomial.
pub const POLYNOMIAL: u32 = 0xEDB8_8320;

/// `TABLE[b]` is the CRC register after shifting the byte `b` through eight
/// steps of the bitwise algorithm starting from 0.
const TABLE: [u32; 256] = make_table();

const fn make_table() -> [u32; 256] {
    let mut table = [0u32; 256];
    let mut byte = 0;
    while byte < 256 {
        let mut reg = byte as u32;
        let mut bit = 0;
        while bit < 8 {
            reg = if reg & 1 != 0 {
                (reg >> 1) ^ POLYNOMIAL
            } else {
                reg >> 1
            };
            bit += 1;
        }
        table[byte] = reg;
        byte += 1;
    }
    table
}

/// An incremental CRC-32 computation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Crc32 {
    register: u32,
}

impl Default for Crc32 {
    fn default() -> Self {
        Self::new()
    }
}

impl Crc32 {
    /// A computation over no bytes yet.
    pub const fn new() -> Self {
        Self { register: !0 }
    }

    /// Feeds `data`; calling it on consecutive pieces equals one call on their
    /// concatenation.
    pub const fn update(&mut self, data: &[u8]) {
        let mut reg = self.register;
        let mut i = 0;
        while i < data.len() {
            // The low byte of the register meets the next input byte; the
            // table supplies the effect of the eight shifts at once.
            reg = (reg >> 8) ^ TABLE[((reg ^ data[i] as u32) & 0xFF) as usize];
            i += 1;
        }
        self.register = reg;
    }

    /// The CRC of all bytes fed so far.
    pub const fn finish(&self) -> u32 {
        !self.register
    }
}

/// The CRC-32 of `data`.
pub const fn crc32(data: &[u8]) -> u32 {
    let mut c = Crc32::new();
    c.update(data);
    c.finish()
}
