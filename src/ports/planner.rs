//! The route layer's planner thread: plans run here, never on the tick. Two request buffers
//! circulate (one with the thread, one spare), so handing the grid over copies into memory
//! allocated at start-up; the newest result comes back over a bounded crossbeam channel and
//! the tick takes it with `try_recv` (lock-free, never waits).

use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Instant;

use crossbeam_channel::{bounded, Receiver, Sender, TryRecvError};

use crate::core::route::{plan, InlinePlanner, PlanRequest, PlanResult, PlannerPort, PriorMap, RouteConfig};

pub struct ThreadPlanner {
    to_thread: Option<Sender<PlanRequest>>,
    from_thread: Receiver<(PlanResult, PlanRequest)>,
    spare: Option<PlanRequest>,
    handle: Option<JoinHandle<()>>,
}

impl ThreadPlanner {
    /// Start the thread; it plans on `prior` too when given (shared, never copied).
    pub fn start(cfg: RouteConfig, prior: Option<Arc<PriorMap>>) -> std::io::Result<Self> {
        let (to_thread, requests) = bounded::<PlanRequest>(1);
        let (results, from_thread) = bounded::<(PlanResult, PlanRequest)>(1);
        let handle = std::thread::Builder::new().name("planner".into()).spawn(move || {
            for req in requests.iter() {
                let t0 = Instant::now();
                let outcome = plan(&req, &cfg, prior.as_deref());
                let result = PlanResult { outcome, goal_id: req.goal_id, plan_ns: t0.elapsed().as_nanos() as u64 };
                if results.send((result, req)).is_err() {
                    break;
                }
            }
        })?;
        Ok(Self { to_thread: Some(to_thread), from_thread, spare: Some(PlanRequest::for_config(&cfg)), handle: Some(handle) })
    }
}

impl PlannerPort for ThreadPlanner {
    fn request(&mut self, fill: &mut dyn FnMut(&mut PlanRequest)) -> bool {
        let (Some(tx), Some(mut req)) = (&self.to_thread, self.spare.take()) else { return false };
        fill(&mut req);
        match tx.try_send(req) {
            Ok(()) => true,
            Err(e) => {
                self.spare = Some(e.into_inner());
                false
            }
        }
    }

    fn poll(&mut self) -> Option<PlanResult> {
        match self.from_thread.try_recv() {
            Ok((result, buf)) => {
                self.spare = Some(buf);
                Some(result)
            }
            Err(TryRecvError::Empty) | Err(TryRecvError::Disconnected) => None,
        }
    }
}

/// The lockstep planner: [`InlinePlanner`] with its plans marked for the allocation probe
/// (they run on the control thread here; in real time [`ThreadPlanner`] runs them on its own).
pub struct LockstepPlanner(InlinePlanner);

impl LockstepPlanner {
    pub fn new(cfg: RouteConfig, prior: Option<Arc<PriorMap>>) -> Self {
        Self(InlinePlanner::new(cfg, prior))
    }
}

impl PlannerPort for LockstepPlanner {
    fn request(&mut self, fill: &mut dyn FnMut(&mut PlanRequest)) -> bool {
        let _planner = crate::ports::alloc_probe::Section::enter(crate::ports::alloc_probe::Owner::Planner);
        self.0.request(fill)
    }
    fn poll(&mut self) -> Option<PlanResult> {
        self.0.poll()
    }
}

impl Drop for ThreadPlanner {
    fn drop(&mut self) {
        // Closing the request channel ends the thread after its current plan.
        self.to_thread.take();
        while self.from_thread.try_recv().is_ok() {}
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::route::PlanOutcome;

    #[test]
    fn plans_on_its_thread_and_hands_results_back_without_blocking() {
        let cfg = RouteConfig { enabled: true, window_m: 10.0, ..RouteConfig::default() };
        let mut p = ThreadPlanner::start(cfg, None).unwrap();
        assert!(p.poll().is_none());
        assert!(p.request(&mut |req| {
            req.origin = [-5.0, -5.0];
            req.start = [0.0, 0.0];
            req.goal = [3.0, 1.0];
            req.goal_id = 4;
        }));
        // While that plan is out, a second request is refused rather than waited for.
        assert!(!p.request(&mut |_| panic!("not called while busy")));
        let t0 = Instant::now();
        let r = loop {
            if let Some(r) = p.poll() {
                break r;
            }
            assert!(t0.elapsed().as_secs() < 10, "no plan");
            std::thread::sleep(std::time::Duration::from_millis(1));
        };
        assert_eq!(r.goal_id, 4);
        let PlanOutcome::Path(path) = r.outcome else { panic!("no path: {:?}", r.outcome) };
        assert!((path[0][0], path[0][1]) == (0.0, 0.0) && *path.last().unwrap() == [3.0, 1.0]);
        assert!(r.plan_ns > 0);
        // The buffer came back: the next request goes out.
        assert!(p.request(&mut |req| req.goal_id = 5));
    }
}
