//! Sizes declared by a file are checked against the file before anything is allocated: a
//! global allocator records the largest single request while a parser runs on a small,
//! CRC-valid file that declares a huge network.

use cat_int8::float::{FloatModel, HEADER_LEN, MAGIC, VERSION};
use cat_int8::format::{encode_config, FormatError};
use cat_int8::{crc32, UNetConfig};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

struct Largest;

static WATCHING: AtomicBool = AtomicBool::new(false);
static LARGEST: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Largest {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if WATCHING.load(Ordering::SeqCst) {
            LARGEST.fetch_max(layout.size(), Ordering::SeqCst);
        }
        // SAFETY: forwarding the caller's layout to the system allocator unchanged.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Largest = Largest;

/// The largest single allocation `f` makes, and its result.
fn largest_allocation<T>(f: impl FnOnce() -> T) -> (usize, T) {
    LARGEST.store(0, Ordering::SeqCst);
    WATCHING.store(true, Ordering::SeqCst);
    let out = f();
    WATCHING.store(false, Ordering::SeqCst);
    (LARGEST.load(Ordering::SeqCst), out)
}

/// A `.catf` header for `config` with no values behind it, declaring its own length and a
/// value count of `count`, sealed with a valid CRC.
fn bare_catf(config: &UNetConfig, count: u32) -> Vec<u8> {
    let total = (HEADER_LEN + 4) as u32;
    let mut b = Vec::new();
    b.extend_from_slice(&MAGIC);
    b.extend_from_slice(&VERSION.to_le_bytes());
    b.extend_from_slice(&(HEADER_LEN as u16).to_le_bytes());
    b.extend_from_slice(&total.to_le_bytes());
    b.extend_from_slice(&count.to_le_bytes());
    b.extend_from_slice(&encode_config(config));
    let crc = crc32(&b);
    b.extend_from_slice(&crc.to_le_bytes());
    b
}

#[test]
fn a_small_float_file_declaring_a_huge_network_allocates_nothing_big() {
    let mut huge = UNetConfig::paper();
    huge.feature_cap = cat_int8::config::MAX_FEATURES;
    huge.base_features = cat_int8::config::MAX_FEATURES;
    let params = huge.parameter_count().expect("a valid configuration");
    assert!(params > 100_000_000, "{params} parameters");
    for count in [0, params as u32] {
        let file = bare_catf(&huge, count);
        assert_eq!(file.len(), 36);
        let (largest, parsed) = largest_allocation(|| FloatModel::from_bytes(&file));
        assert!(
            matches!(parsed, Err(FormatError::Inconsistent(_))),
            "{parsed:?}"
        );
        assert!(
            largest < 64 * 1024,
            "parsing a 36-byte file allocated {largest} bytes at once"
        );
    }
}
