//! Lending the devices to a worker thread for one job, so that a front-end with a screen to draw
//! (the console's UI thread) never waits on a device call: applying a profile, a wizard step,
//! a reconnect or a single feature set runs on the worker while the screen keeps drawing, and
//! the devices come home when the job is done.
//!
//! The owner (`R`, the console's rig) is in exactly one place at a time: home, or with the one
//! job out. A job that panics still hands the owner back (its result says it panicked), so a bug
//! in one job never loses the devices; their read-back state stays in the device store either way.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use crossbeam_channel::{Receiver, TryRecvError};

/// What a finished job hands back: its result, or the panic message of a job that panicked.
pub type JobResult<T> = Result<T, String>;

struct Out<R, T> {
    name: String,
    since: std::time::Instant,
    done: Receiver<(R, JobResult<T>)>,
    thread: Option<JoinHandle<()>>,
}

/// An owner (`R`) that is either home or lent to one job whose result is a `T`.
pub struct Lender<R, T> {
    home: Option<R>,
    out: Option<Out<R, T>>,
}

impl<R: Send + 'static, T: Send + 'static> Lender<R, T> {
    pub fn new(owner: R) -> Self {
        Lender {
            home: Some(owner),
            out: None,
        }
    }

    /// The owner, when no job has it.
    pub fn home(&self) -> Option<&R> {
        self.home.as_ref()
    }

    pub fn home_mut(&mut self) -> Option<&mut R> {
        self.home.as_mut()
    }

    /// The name of the job out, if one is.
    pub fn busy(&self) -> Option<&str> {
        self.out.as_ref().map(|o| o.name.as_str())
    }

    /// The name of the job out and how long it has been out.
    pub fn busy_for(&self) -> Option<(&str, std::time::Duration)> {
        self.out
            .as_ref()
            .map(|o| (o.name.as_str(), o.since.elapsed()))
    }

    /// Lends the owner to `job` on a new thread. Refused (the job handed back) when a job is
    /// already out or the thread cannot be started.
    #[allow(clippy::result_large_err)]
    pub fn lend<F>(&mut self, name: &str, job: F) -> Result<(), F>
    where
        F: FnOnce(&mut R) -> T + Send + 'static,
    {
        if self.out.is_some() {
            return Err(job);
        }
        let Some(owner) = self.home.take() else {
            return Err(job);
        };
        // Owner and job go to the thread through a slot, so that a thread that cannot be
        // started hands both back instead of dropping the devices with it.
        let slot = Arc::new(Mutex::new(Some((owner, job))));
        let theirs = slot.clone();
        let (tx, rx) = crossbeam_channel::bounded(1);
        let spawned = std::thread::Builder::new()
            .name(format!("devices: {name}"))
            .spawn(move || {
                let Some((mut owner, job)) = take(&theirs) else {
                    return;
                };
                let result = catch_unwind(AssertUnwindSafe(|| job(&mut owner))).map_err(|p| {
                    p.downcast_ref::<&str>()
                        .map(|s| s.to_string())
                        .or_else(|| p.downcast_ref::<String>().cloned())
                        .unwrap_or_else(|| "a device job panicked".into())
                });
                let _ = tx.send((owner, result));
            });
        match spawned {
            Ok(thread) => {
                self.out = Some(Out {
                    name: name.to_string(),
                    since: std::time::Instant::now(),
                    done: rx,
                    thread: Some(thread),
                });
                Ok(())
            }
            Err(e) => {
                tracing::error!("cannot start a device job thread: {e}");
                let (owner, job) =
                    take(&slot).expect("a thread that never started took nothing from the slot");
                self.home = Some(owner);
                Err(job)
            }
        }
    }

    /// The finished job's result, the owner home again; `None` while it runs (or none is out).
    pub fn poll(&mut self) -> Option<JobResult<T>> {
        let out = self.out.as_mut()?;
        match out.done.try_recv() {
            Ok(done) => Some(self.come_home(done)),
            Err(TryRecvError::Empty) => None,
            Err(TryRecvError::Disconnected) => {
                // Cannot happen: the thread always sends before it ends.
                self.out = None;
                Some(Err(
                    "the device job thread ended without handing the devices back".into(),
                ))
            }
        }
    }

    /// Waits for the job out, if any; its result, the owner home again.
    pub fn wait(&mut self) -> Option<JobResult<T>> {
        let out = self.out.as_mut()?;
        match out.done.recv() {
            Ok(done) => Some(self.come_home(done)),
            Err(_) => {
                self.out = None;
                Some(Err(
                    "the device job thread ended without handing the devices back".into(),
                ))
            }
        }
    }

    fn come_home(&mut self, (owner, result): (R, JobResult<T>)) -> JobResult<T> {
        if let Some(mut out) = self.out.take() {
            if let Some(t) = out.thread.take() {
                let _ = t.join();
            }
        }
        self.home = Some(owner);
        result
    }
}

fn take<X>(slot: &Mutex<Option<X>>) -> Option<X> {
    match slot.lock() {
        Ok(mut x) => x.take(),
        Err(p) => p.into_inner().take(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_owner_goes_out_with_the_job_and_comes_home_with_its_result() {
        let mut l: Lender<Vec<u32>, usize> = Lender::new(vec![1, 2]);
        let (go_tx, go_rx) = crossbeam_channel::bounded::<()>(0);
        assert!(l
            .lend("push", move |v| {
                let _ = go_rx.recv();
                v.push(3);
                v.len()
            })
            .is_ok());
        assert_eq!(l.busy(), Some("push"));
        assert!(l.home().is_none(), "lent out");
        assert!(l.lend("second", |v| v.len()).is_err(), "one job at a time");
        assert!(l.poll().is_none(), "still running");
        go_tx.send(()).unwrap();
        assert_eq!(l.wait(), Some(Ok(3)));
        assert_eq!(l.home(), Some(&vec![1, 2, 3]));
        assert_eq!(l.busy(), None);
        assert_eq!(l.wait(), None, "nothing out");
    }

    #[test]
    fn a_job_that_panics_still_hands_the_owner_back() {
        let mut l: Lender<u32, u32> = Lender::new(7);
        l.lend("boom", |_| panic!("the camera exploded")).ok();
        let r = l.wait().unwrap();
        assert_eq!(r, Err("the camera exploded".to_string()));
        assert_eq!(l.home(), Some(&7));
    }
}
