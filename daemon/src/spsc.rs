//! The bounded single-producer single-consumer rings between the control thread and the IPC
//! thread: the maintained `rtrb` crate (wait-free, allocation-free after construction, no
//! system call, head and tail on separate cache lines), behind the two operations the link uses.

/// The producing end.
pub struct Producer<T>(rtrb::Producer<T>);
/// The consuming end.
pub struct Consumer<T>(rtrb::Consumer<T>);

/// A ring holding up to `capacity` records.
pub fn channel<T: Copy + Send>(capacity: usize) -> (Producer<T>, Consumer<T>) {
    let (p, c) = rtrb::RingBuffer::new(capacity.max(1));
    (Producer(p), Consumer(c))
}

impl<T> Producer<T> {
    /// Appends `v`; false (and nothing written) when the ring is full.
    #[inline]
    pub fn push(&mut self, v: T) -> bool {
        self.0.push(v).is_ok()
    }
}

impl<T> Consumer<T> {
    #[inline]
    pub fn pop(&mut self) -> Option<T> {
        self.0.pop().ok()
    }

    pub fn len(&self) -> usize {
        self.0.slots()
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fifo_order_full_and_empty() {
        let (mut p, mut c) = channel::<u32>(4);
        assert_eq!(c.pop(), None);
        for i in 0..4 {
            assert!(p.push(i));
        }
        assert!(!p.push(99), "full");
        assert_eq!(c.len(), 4);
        for i in 0..4 {
            assert_eq!(c.pop(), Some(i));
        }
        assert_eq!(c.pop(), None);
    }

    #[test]
    fn threads_see_every_record_in_order() {
        let (mut p, mut c) = channel::<u64>(64);
        let n = 200_000u64;
        let t = std::thread::spawn(move || {
            let mut i = 0;
            while i < n {
                if p.push(i) {
                    i += 1;
                } else {
                    std::hint::spin_loop();
                }
            }
        });
        let mut want = 0;
        while want < n {
            if let Some(v) = c.pop() {
                assert_eq!(v, want);
                want += 1;
            }
        }
        t.join().unwrap();
    }
}
