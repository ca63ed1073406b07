//! CRC-32 (IEEE 802.3, the one of zip, PNG and Ethernet), table driven, for the map file.
//!
//! Parameters: polynomial `0x04C11DB7` processed bit-reflected (`0xEDB88320`), initial
//! value `0xFFFFFFFF`, input and output reflected, final XOR `0xFFFFFFFF`; the check
//! value of the ASCII bytes `123456789` is `0xCBF43926`. The 256-entry table is computed
//! at compile time, so the code is `no_std`, allocation-free and a byte per table lookup.

/// The byte-wise lookup table: entry `i` is the CRC register after shifting in byte `i`.
const TABLE: [u32; 256] = make_table();

const fn make_table() -> [u32; 256] {
    let mut table = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
            k += 1;
        }
        table[i] = c;
        i += 1;
    }
    table
}

/// An incremental CRC-32: feed bytes with [`Crc32::update`], read the checksum with
/// [`Crc32::finish`]. Splitting the input into any chunks gives the same result.
#[derive(Clone, Copy, Debug)]
pub struct Crc32(u32);

impl Default for Crc32 {
    fn default() -> Self {
        Crc32::new()
    }
}

impl Crc32 {
    /// A checksum over no bytes yet.
    pub const fn new() -> Crc32 {
        Crc32(0xFFFF_FFFF)
    }

    /// Adds `bytes` to the checksum.
    pub fn update(&mut self, bytes: &[u8]) {
        let mut c = self.0;
        for &b in bytes {
            c = TABLE[((c ^ b as u32) & 0xFF) as usize] ^ (c >> 8);
        }
        self.0 = c;
    }

    /// The CRC-32 of all bytes added so far.
    pub const fn finish(&self) -> u32 {
        self.0 ^ 0xFFFF_FFFF
    }
}

/// The CRC-32 of `bytes`.
///
/// ```
/// assert_eq!(tracker_core::crc32::crc32(b"123456789"), 0xCBF4_3926);
/// ```
pub fn crc32(bytes: &[u8]) -> u32 {
    let mut c = Crc32::new();
    c.update(bytes);
    c.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The textbook bit-at-a-time definition, to check the table against.
    fn bitwise(bytes: &[u8]) -> u32 {
        let mut c = 0xFFFF_FFFFu32;
        for &b in bytes {
            c ^= b as u32;
            for _ in 0..8 {
                let mask = (c & 1).wrapping_neg();
                c = (c >> 1) ^ (0xEDB8_8320 & mask);
            }
        }
        !c
    }

    #[test]
    fn known_check_values() {
        assert_eq!(crc32(b""), 0);
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(crc32(b"a"), 0xE8B7_BE43);
        assert_eq!(
            crc32(b"The quick brown fox jumps over the lazy dog"),
            0x414F_A339
        );
        assert_eq!(crc32(&[0u8; 32]), 0x190A_55AD);
    }

    #[test]
    fn table_matches_bitwise_and_chunking_is_invisible() {
        let mut rng = crate::test_util::Rng::new(3);
        let data: std::vec::Vec<u8> = (0..1000).map(|_| rng.next_u64() as u8).collect();
        assert_eq!(crc32(&data), bitwise(&data));
        for split in [0, 1, 7, 500, 999, 1000] {
            let mut c = Crc32::new();
            c.update(&data[..split]);
            c.update(&data[split..]);
            assert_eq!(c.finish(), crc32(&data), "split at {split}");
        }
        // Every single-bit flip changes the checksum.
        let base = crc32(&data[..64]);
        let mut buf = [0u8; 64];
        buf.copy_from_slice(&data[..64]);
        for bit in 0..64 * 8 {
            buf[bit / 8] ^= 1 << (bit % 8);
            assert_ne!(crc32(&buf), base, "bit {bit}");
            buf[bit / 8] ^= 1 << (bit % 8);
        }
    }
}
