//! Execution slots handed out in order of arrival: K at a time, and a run launched before another
//! starts before it, whatever order their threads happen to be scheduled in (a ticket is taken when
//! work is launched, on the launching thread; the slot is waited for on the work's own thread).

use std::collections::BTreeSet;
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

/// How often a waiter checks whether it should give up (a stop while queued).
const GIVE_UP_CHECK: Duration = Duration::from_millis(50);

#[derive(Debug)]
pub struct Slots {
    state: Mutex<State>,
    changed: Condvar,
}

#[derive(Debug)]
struct State {
    free: usize,
    /// The next ticket to hand out, and the ticket whose turn it is.
    next: u64,
    serving: u64,
    /// Tickets whose holders left before their turn.
    abandoned: BTreeSet<u64>,
}

/// A place in the queue.
#[derive(Debug)]
pub struct Ticket(u64);

/// A slot held; given back when dropped.
#[derive(Debug)]
pub struct Slot(Arc<Slots>);

impl Slots {
    pub fn new(count: usize) -> Arc<Slots> {
        Arc::new(Slots {
            state: Mutex::new(State {
                free: count.max(1),
                next: 0,
                serving: 0,
                abandoned: BTreeSet::new(),
            }),
            changed: Condvar::new(),
        })
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Takes the next place in the queue.
    pub fn ticket(&self) -> Ticket {
        let mut state = self.lock();
        state.next += 1;
        Ticket(state.next - 1)
    }

    /// Waits (blocking) for the ticket's turn and a free slot; None, leaving the queue, as soon as
    /// `give_up` says so.
    pub fn wait(self: &Arc<Self>, ticket: Ticket, give_up: impl Fn() -> bool) -> Option<Slot> {
        let mut state = self.lock();
        loop {
            loop {
                let serving = state.serving;
                if !state.abandoned.remove(&serving) {
                    break;
                }
                state.serving += 1;
            }
            if state.serving == ticket.0 && state.free > 0 {
                state.free -= 1;
                state.serving += 1;
                self.changed.notify_all();
                return Some(Slot(self.clone()));
            }
            if give_up() {
                state.abandoned.insert(ticket.0);
                self.changed.notify_all();
                return None;
            }
            state = self
                .changed
                .wait_timeout(state, GIVE_UP_CHECK)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }
}

impl Drop for Slot {
    fn drop(&mut self) {
        self.0.lock().free += 1;
        self.0.changed.notify_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicBool, Ordering};

    /// Tickets taken in order get their slots in that order, whatever order the waiting threads
    /// start in; a waiter that gives up is skipped.
    #[test]
    fn slots_go_in_order_of_arrival() {
        let slots = Slots::new(1);
        let first = slots.wait(slots.ticket(), || false).unwrap();
        let tickets: Vec<Ticket> = (0..5).map(|_| slots.ticket()).collect();
        let order = Arc::new(Mutex::new(Vec::new()));
        let leave = Arc::new(AtomicBool::new(false));
        let threads: Vec<_> = tickets
            .into_iter()
            .enumerate()
            .rev()
            .map(|(i, ticket)| {
                let (slots, order, leave) = (slots.clone(), order.clone(), leave.clone());
                std::thread::spawn(move || {
                    let slot = slots.wait(ticket, || i == 2 && leave.load(Ordering::SeqCst));
                    if slot.is_some() {
                        order.lock().unwrap().push(i);
                        std::thread::sleep(Duration::from_millis(10));
                    }
                })
            })
            .collect();
        leave.store(true, Ordering::SeqCst);
        std::thread::sleep(Duration::from_millis(200));
        drop(first);
        for t in threads {
            t.join().unwrap();
        }
        assert_eq!(*order.lock().unwrap(), [0, 1, 3, 4]);
    }
}
