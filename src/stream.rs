//! Hand-off between threads that never blocks the producer: a bounded queue that drops the oldest
//! item when full (and counts the drops), a latest-value slot for snapshots, and a bounded pool
//! of spent byte buffers going back to their producer.
//!
//! Capture must never wait for a slow engine, and the engine must never wait for a slow console
//! (bottom's collector pattern): memory stays bounded and lost work is visible as a counter.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

struct Shared<T> {
    queue: Mutex<VecDeque<T>>,
    ready: Condvar,
    capacity: usize,
    dropped: AtomicU64,
    closed: AtomicBool,
}

/// Producer side of a [`drop_oldest`] queue.
pub struct DropSender<T> {
    shared: Arc<Shared<T>>,
}

/// Consumer side of a [`drop_oldest`] queue.
pub struct DropReceiver<T> {
    shared: Arc<Shared<T>>,
}

/// Why a receive returned nothing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RecvError {
    /// Nothing arrived within the timeout.
    Timeout,
    /// The sender is gone and the queue is empty.
    Closed,
}

/// A queue holding at most `capacity` items (at least 1); sending to a full queue drops the oldest.
pub fn drop_oldest<T>(capacity: usize) -> (DropSender<T>, DropReceiver<T>) {
    let shared = Arc::new(Shared {
        queue: Mutex::new(VecDeque::with_capacity(capacity.max(1))),
        ready: Condvar::new(),
        capacity: capacity.max(1),
        dropped: AtomicU64::new(0),
        closed: AtomicBool::new(false),
    });
    (
        DropSender {
            shared: shared.clone(),
        },
        DropReceiver { shared },
    )
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    // A panic in another thread while holding the lock leaves the queue itself consistent
    // (push/pop are single operations), so carry on with the data.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl<T> DropSender<T> {
    /// Queues `item`; returns the item dropped to make room, if any. Never blocks.
    pub fn send(&self, item: T) -> Option<T> {
        let mut q = lock(&self.shared.queue);
        let evicted = if q.len() >= self.shared.capacity {
            self.shared.dropped.fetch_add(1, Ordering::Relaxed);
            q.pop_front()
        } else {
            None
        };
        q.push_back(item);
        drop(q);
        self.shared.ready.notify_one();
        evicted
    }

    /// Items dropped so far because the consumer fell behind.
    pub fn dropped(&self) -> u64 {
        self.shared.dropped.load(Ordering::Relaxed)
    }
}

impl<T> Drop for DropSender<T> {
    fn drop(&mut self) {
        self.shared.closed.store(true, Ordering::Release);
        self.shared.ready.notify_all();
    }
}

impl<T> DropReceiver<T> {
    /// Waits up to `timeout` for the oldest queued item.
    pub fn recv_timeout(&self, timeout: Duration) -> Result<T, RecvError> {
        let mut q = lock(&self.shared.queue);
        loop {
            if let Some(item) = q.pop_front() {
                return Ok(item);
            }
            if self.shared.closed.load(Ordering::Acquire) {
                return Err(RecvError::Closed);
            }
            let (guard, res) = self
                .shared
                .ready
                .wait_timeout(q, timeout)
                .unwrap_or_else(|e| e.into_inner());
            q = guard;
            if res.timed_out() && q.is_empty() {
                return Err(if self.shared.closed.load(Ordering::Acquire) {
                    RecvError::Closed
                } else {
                    RecvError::Timeout
                });
            }
        }
    }

    /// Takes the oldest queued item without waiting.
    pub fn try_recv(&self) -> Option<T> {
        lock(&self.shared.queue).pop_front()
    }

    /// Items dropped so far because this consumer fell behind.
    pub fn dropped(&self) -> u64 {
        self.shared.dropped.load(Ordering::Relaxed)
    }

    /// Items waiting now (never more than the capacity).
    pub fn len(&self) -> usize {
        lock(&self.shared.queue).len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A single-value mailbox: the writer replaces, the reader takes the newest. For snapshots, where
/// only the latest matters.
pub struct Latest<T> {
    slot: Mutex<Option<T>>,
    replaced: AtomicU64,
}

impl<T> Default for Latest<T> {
    fn default() -> Self {
        Latest {
            slot: Mutex::new(None),
            replaced: AtomicU64::new(0),
        }
    }
}

impl<T> Latest<T> {
    pub fn new() -> Self {
        Self::default()
    }

    /// Publishes `value`, discarding an unread older one.
    pub fn publish(&self, value: T) {
        if lock(&self.slot).replace(value).is_some() {
            self.replaced.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Takes the newest value, if one arrived since the last take.
    pub fn take(&self) -> Option<T> {
        lock(&self.slot).take()
    }

    /// Snapshots overwritten before anyone read them.
    pub fn stale(&self) -> u64 {
        self.replaced.load(Ordering::Relaxed)
    }
}

/// A bounded pool of spent byte buffers (frame data) for a producer that would otherwise allocate
/// one per item: consumers give buffers back through a [`Recycler`], the producer takes them.
/// Nothing waits and nothing is required: a buffer dropped anywhere is just not returned, an
/// empty pool allocates, a full one drops what is given, so the pool never holds more than its
/// bound.
#[derive(Clone)]
pub struct BufferPool {
    tx: crossbeam_channel::Sender<Vec<u8>>,
    rx: crossbeam_channel::Receiver<Vec<u8>>,
}

/// The consumers' end of a [`BufferPool`]: clone freely.
#[derive(Clone)]
pub struct Recycler {
    tx: crossbeam_channel::Sender<Vec<u8>>,
}

impl BufferPool {
    /// A pool holding at most `bound` spent buffers (at least 1).
    pub fn new(bound: usize) -> Self {
        let (tx, rx) = crossbeam_channel::bounded(bound.max(1));
        BufferPool { tx, rx }
    }

    /// A buffer of `len` bytes: a spent one when the pool has one (its bytes are whatever it
    /// held: the caller overwrites them), else a new zeroed one.
    pub fn take(&self, len: usize) -> Vec<u8> {
        match self.rx.try_recv() {
            Ok(mut buf) => {
                // Same length as last time: no write. Shorter (a truncated frame): the rest is
                // zero-filled; longer: cut, the capacity kept.
                buf.resize(len, 0);
                buf
            }
            Err(_) => vec![0; len],
        }
    }

    pub fn recycler(&self) -> Recycler {
        Recycler {
            tx: self.tx.clone(),
        }
    }

    /// Spent buffers waiting in the pool.
    pub fn len(&self) -> usize {
        self.rx.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rx.is_empty()
    }
}

impl Recycler {
    /// Gives a spent buffer back; dropped if the pool is full. Never blocks.
    pub fn give(&self, buf: Vec<u8>) {
        if buf.capacity() > 0 {
            let _ = self.tx.try_send(buf);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn full_queue_drops_oldest_and_counts() {
        let (tx, rx) = drop_oldest(2);
        assert_eq!(tx.send(1), None);
        assert_eq!(tx.send(2), None);
        assert_eq!(tx.send(3), Some(1));
        assert_eq!(tx.dropped(), 1);
        assert_eq!(rx.len(), 2);
        assert_eq!(rx.try_recv(), Some(2));
        assert_eq!(rx.recv_timeout(Duration::from_millis(1)), Ok(3));
        assert_eq!(
            rx.recv_timeout(Duration::from_millis(1)),
            Err(RecvError::Timeout)
        );
        drop(tx);
        assert_eq!(
            rx.recv_timeout(Duration::from_millis(1)),
            Err(RecvError::Closed)
        );
    }

    #[test]
    fn slow_consumer_memory_bounded() {
        let (tx, rx) = drop_oldest(4);
        let producer = std::thread::spawn(move || {
            for i in 0..10_000u32 {
                tx.send(i);
            }
            tx.dropped()
        });
        let dropped = producer.join().unwrap();
        let mut got = Vec::new();
        while let Some(v) = rx.try_recv() {
            got.push(v);
        }
        assert!(got.len() <= 4);
        assert_eq!(dropped as usize + got.len(), 10_000);
        assert_eq!(*got.last().unwrap(), 9_999);
    }

    #[test]
    fn latest_keeps_newest() {
        let l = Latest::new();
        l.publish(1);
        l.publish(2);
        assert_eq!(l.stale(), 1);
        assert_eq!(l.take(), Some(2));
        assert_eq!(l.take(), None);
    }

    #[test]
    fn buffer_pool_reuses_given_buffers_and_stays_bounded() {
        let pool = BufferPool::new(2);
        let r = pool.recycler();
        let a = pool.take(16);
        assert_eq!(a, vec![0; 16], "an empty pool allocates a zeroed buffer");
        let ptr = a.as_ptr();
        r.give(a);
        let b = pool.take(16);
        assert_eq!(b.as_ptr(), ptr, "the given buffer comes back");
        // A truncated buffer comes back at full length.
        let mut c = b;
        c.truncate(4);
        r.give(c);
        assert_eq!(pool.take(16).len(), 16);
        // Three given to a pool of two: one is dropped, none waits.
        for _ in 0..3 {
            r.give(vec![1; 8]);
        }
        assert_eq!(pool.len(), 2);
        let _ = pool.take(8);
        let _ = pool.take(8);
        assert!(pool.is_empty());
        assert_eq!(pool.take(8), vec![0; 8], "empty again: a new buffer");
    }
}
