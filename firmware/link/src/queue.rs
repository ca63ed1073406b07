//! The transmit queue between the application and a UART driver: a byte ring that takes a
//! message whole or not at all.
//!
//! One [`Producer`] (the application, between frames) appends messages; one [`Consumer`]
//! (the UART's interrupt handler or DMA completion) takes the bytes in order, as
//! contiguous runs for a DMA transfer. A message that does not fit in the free space is
//! dropped and counted, so the application never waits for the link and the link never
//! carries part of a message the firmware gave up on: every byte the consumer sees belongs
//! to a message that is entirely in the ring.
//!
//! Positions are byte counts since the start (`u32`, wrapping), so the producer can tell
//! when the consumer has passed the end of a given message, and the consumer records the
//! board time of its latest hand-over ([`Producer::sent`]).

use core::cell::UnsafeCell;
use core::sync::atomic::{AtomicU32, Ordering};

/// A ring of `N` bytes (`N` a power of two, at most 2^31).
pub struct TxQueue<const N: usize> {
    buf: UnsafeCell<[u8; N]>,
    /// Bytes ever appended (written by the producer only).
    head: AtomicU32,
    /// Bytes ever handed to the link (written by the consumer only).
    tail: AtomicU32,
    /// Board time (low 32 bits of its clock) of the latest hand-over.
    stamp: AtomicU32,
}

// SAFETY: the producer only writes bytes outside `[tail, head)` and publishes them with a
// release store of `head`; the consumer only reads bytes inside it and releases them with a
// release store of `tail`. `split` hands out one producer and one consumer per exclusive
// borrow, so no two contexts write the same positions.
unsafe impl<const N: usize> Sync for TxQueue<N> {}

impl<const N: usize> Default for TxQueue<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> TxQueue<N> {
    /// An empty queue.
    pub const fn new() -> TxQueue<N> {
        const { assert!(N.is_power_of_two() && N <= 1 << 31) };
        TxQueue {
            buf: UnsafeCell::new([0; N]),
            head: AtomicU32::new(0),
            tail: AtomicU32::new(0),
            stamp: AtomicU32::new(0),
        }
    }

    /// The queue's two ends.
    pub fn split(&mut self) -> (Producer<'_, N>, Consumer<'_, N>) {
        let q: &TxQueue<N> = self;
        (
            Producer {
                q,
                pushed: 0,
                dropped: 0,
            },
            Consumer { q },
        )
    }

    fn base(&self) -> *mut u8 {
        self.buf.get().cast::<u8>()
    }
}

/// The message was not queued: the free space is smaller than the message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Full;

/// The application's end: appends whole messages.
pub struct Producer<'a, const N: usize> {
    q: &'a TxQueue<N>,
    pushed: u32,
    dropped: u32,
}

impl<const N: usize> Producer<'_, N> {
    /// Bytes free for the next message.
    pub fn free(&self) -> usize {
        N - self.queued()
    }

    /// Bytes queued and not yet handed to the link.
    pub fn queued(&self) -> usize {
        let head = self.q.head.load(Ordering::Relaxed);
        head.wrapping_sub(self.q.tail.load(Ordering::Acquire)) as usize
    }

    /// Appends all of `msg`, or nothing when it does not fit (counted in
    /// [`Producer::dropped`]); never waits. Returns the stream position just past it, to
    /// compare with [`Producer::sent`].
    ///
    /// # Errors
    /// [`Full`] when fewer than `msg.len()` bytes are free.
    pub fn push(&mut self, msg: &[u8]) -> Result<u32, Full> {
        if msg.len() > self.free() {
            self.dropped = self.dropped.wrapping_add(1);
            return Err(Full);
        }
        let head = self.q.head.load(Ordering::Relaxed);
        let at = head as usize % N;
        let first = msg.len().min(N - at);
        // SAFETY: `[head, head + len)` is free space (checked above against the acquired
        // tail), which the consumer never reads until `head` is published below; both runs
        // lie inside the `N`-byte buffer.
        unsafe {
            core::ptr::copy_nonoverlapping(msg.as_ptr(), self.q.base().add(at), first);
            core::ptr::copy_nonoverlapping(
                msg.as_ptr().add(first),
                self.q.base(),
                msg.len() - first,
            );
        }
        let end = head.wrapping_add(msg.len() as u32);
        self.q.head.store(end, Ordering::Release);
        self.pushed = self.pushed.wrapping_add(1);
        Ok(end)
    }

    /// The stream position the link has reached (bytes handed over since the start) and
    /// the board time stamp of that latest hand-over.
    pub fn sent(&self) -> (u32, u32) {
        let tail = self.q.tail.load(Ordering::Acquire);
        (tail, self.q.stamp.load(Ordering::Relaxed))
    }

    /// Whether the link has taken every byte up to stream position `end`.
    pub fn has_sent(&self, end: u32) -> bool {
        // Positions within half the u32 range of each other compare by their difference.
        (self.sent().0.wrapping_sub(end) as i32) >= 0
    }

    /// Messages queued so far.
    pub fn pushed(&self) -> u32 {
        self.pushed
    }

    /// Messages dropped so far because the queue was full.
    pub fn dropped(&self) -> u32 {
        self.dropped
    }
}

/// The link's end: takes the queued bytes in order.
pub struct Consumer<'a, const N: usize> {
    q: &'a TxQueue<N>,
}

impl<const N: usize> Consumer<'_, N> {
    /// The next queued bytes, as one contiguous run (up to the end of the ring; the rest
    /// follows after [`Consumer::consume`]). Empty when nothing is queued. The bytes stay
    /// valid until they are consumed, so a DMA transfer may read them meanwhile.
    pub fn ready(&self) -> &[u8] {
        let head = self.q.head.load(Ordering::Acquire);
        let tail = self.q.tail.load(Ordering::Relaxed);
        let at = tail as usize % N;
        let len = (head.wrapping_sub(tail) as usize).min(N - at);
        // SAFETY: `[tail, tail + len)` was published by the producer's release store of
        // `head` (acquired above) and is not written again before `consume` releases it;
        // it lies inside the buffer.
        unsafe { core::slice::from_raw_parts(self.q.base().add(at), len) }
    }

    /// Marks the first `n` bytes of [`Consumer::ready`] as handed to the link at board
    /// time `stamp` (low 32 bits of the board clock).
    ///
    /// # Panics
    /// When `n` exceeds the queued bytes (a driver bug).
    pub fn consume(&mut self, n: usize, stamp: u32) {
        let head = self.q.head.load(Ordering::Acquire);
        let tail = self.q.tail.load(Ordering::Relaxed);
        assert!(
            n <= head.wrapping_sub(tail) as usize,
            "consumed past the queue"
        );
        self.q.stamp.store(stamp, Ordering::Relaxed);
        self.q
            .tail
            .store(tail.wrapping_add(n as u32), Ordering::Release);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    extern crate std;
    use std::vec::Vec;

    /// A message of `len` bytes, each telling its message and position.
    fn message(id: u8, len: usize) -> Vec<u8> {
        (0..len)
            .map(|k| id.wrapping_mul(31).wrapping_add(k as u8))
            .collect()
    }

    #[test]
    fn full_queue_drops_whole_messages() {
        let mut q = TxQueue::<64>::new();
        let (mut p, mut c) = q.split();
        assert_eq!(p.push(&message(0, 40)), Ok(40));
        assert_eq!(p.push(&message(1, 30)), Err(Full));
        assert_eq!(p.push(&message(2, 24)), Ok(64));
        assert_eq!(p.push(&[7]), Err(Full));
        assert_eq!((p.pushed(), p.dropped(), p.free()), (2, 2, 0));
        // Nothing of a dropped message is queued: the consumer sees exactly 0 then 2.
        let mut out = Vec::new();
        while !c.ready().is_empty() {
            let n = c.ready().len().min(10);
            out.extend_from_slice(&c.ready()[..n]);
            c.consume(n, out.len() as u32);
        }
        assert_eq!(out, [message(0, 40), message(2, 24)].concat());
        assert_eq!(p.sent(), (64, 64));
        assert!(p.has_sent(40) && p.has_sent(64) && !p.has_sent(65));
    }

    #[test]
    fn messages_wrap_around_the_ring_intact() {
        let mut q = TxQueue::<32>::new();
        let (mut p, mut c) = q.split();
        p.push(&message(0, 20)).unwrap();
        c.consume(20, 1);
        // 20 bytes from position 20: 12 before the end, 8 after.
        assert_eq!(p.push(&message(1, 20)), Ok(40));
        assert_eq!(c.ready(), &message(1, 20)[..12]);
        c.consume(12, 2);
        assert_eq!(c.ready(), &message(1, 20)[12..]);
        c.consume(8, 3);
        assert!(c.ready().is_empty());
    }

    /// Random pushes and partial drains: the link's byte stream is always exactly the
    /// accepted messages in order, and every refusal is counted.
    #[test]
    fn the_stream_is_the_accepted_messages() {
        let mut q = TxQueue::<256>::new();
        let (mut p, mut c) = q.split();
        let mut state = 0x1234_5678u32;
        let mut rand = |m: u32| {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (state >> 8) % m
        };
        let (mut accepted, mut out, mut refused) = (Vec::new(), Vec::new(), 0);
        for id in 0..5000u32 {
            let msg = message(id as u8, 1 + rand(120) as usize);
            let fits = msg.len() <= p.free();
            match p.push(&msg) {
                Ok(_) => {
                    assert!(fits);
                    accepted.extend_from_slice(&msg);
                }
                Err(Full) => {
                    assert!(!fits);
                    refused += 1;
                }
            }
            for _ in 0..rand(3) {
                let n = (rand(90) as usize).min(c.ready().len());
                out.extend_from_slice(&c.ready()[..n]);
                c.consume(n, id);
            }
        }
        while !c.ready().is_empty() {
            let n = c.ready().len();
            out.extend_from_slice(c.ready());
            c.consume(n, 0);
        }
        assert_eq!(out, accepted);
        assert_eq!(p.dropped(), refused);
        assert!(
            refused > 100 && p.pushed() > 1000,
            "{refused} {}",
            p.pushed()
        );
    }

    #[test]
    #[should_panic(expected = "consumed past the queue")]
    fn consuming_more_than_queued_panics() {
        let mut q = TxQueue::<16>::new();
        let (mut p, mut c) = q.split();
        p.push(&[1, 2, 3]).unwrap();
        c.consume(4, 0);
    }
}
