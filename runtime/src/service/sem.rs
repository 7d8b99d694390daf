//! A second service type for the run's state, which `encircle-bench delivery` measures against
//! the run's own: iceoryx2's `ipc::Service` in every part but the event, which is a
//! process-shared POSIX semaphore in shared memory instead of a Unix datagram socket. A notify is
//! then `sem_post`: an atomic increment, and a futex wake only if the listener is blocked in
//! `sem_wait`. It has no file descriptor, so it cannot be attached to a WaitSet, which is why the
//! run does not use it. It lives here, beside the run's services, so that every iceoryx2 service
//! is built in one module from the same contract (`with_params`, the run's shape).

use core::fmt::Debug;

use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use iceoryx2_cal::shm_allocator::bump_allocator::BumpAllocator;
use iceoryx2_cal::shm_allocator::pool_allocator::PoolAllocator;
use iceoryx2_cal::*;

use crate::clock::monotonic_ns;
use crate::contract::service_name;
use crate::msg::{StateHeader, UavState};
use crate::service::{with_params, Domain, AGENT_BUFFER};
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

/// `ipc::Service` with `Event = SemaphoreShmCountingBitSet`.
#[derive(Debug, Clone)]
pub struct SemService {}

impl iceoryx2::service::Service for SemService {
    type StaticStorage = static_storage::recommended::Ipc;
    type ConfigSerializer = serialize::recommended::Recommended;
    type PersistentDynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
        dynamic_storage::recommended::PersistentIpc<T>;
    type Bag = bag::recommended::Recommended;
    type DynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
        dynamic_storage::recommended::Ipc<T>;
    type ServiceNameHasher = hash::recommended::Recommended;
    type SharedMemory = shared_memory::recommended::Ipc<PoolAllocator>;
    type ResizableSharedMemory = resizable_shared_memory::recommended::Ipc<PoolAllocator>;
    type Connection = zero_copy_connection::recommended::Ipc;
    type Event = event::SemaphoreShmCountingBitSet;
    type Monitoring = monitoring::recommended::Ipc;
    type Reactor = reactor::recommended::Ipc;
    type ArcThreadSafetyPolicy<T: Send + Debug + Abandonable> =
        arc_sync_policy::single_threaded::SingleThreaded<T>;
    type BlackboardMgmt<KeyType: Send + Sync + Debug + ZeroCopySend + 'static> =
        dynamic_storage::recommended::Ipc<KeyType>;
    type BlackboardPayload = shared_memory::recommended::Ipc<BumpAllocator>;
    type UniqueId = iceoryx2::unique_id_generator::unique_system_id::UniqueSystemId;
}

impl iceoryx2::service::internal::ServiceInternal<SemService> for SemService {}

/// The bench's state services of [`SemService`]: a publish-subscribe service with the same
/// payload and parameters as the run's state, and its wake-up event. The names differ from the
/// `ipc::Service` ones, so that neither type opens the other's files.
pub struct SemServices {
    name: String,
    /// The run's N: the entries of every sample.
    n: usize,
    pubsub: PubSubFactory<SemService, [UavState], StateHeader>,
    event: EventFactory<SemService>,
    /// Dropped last: the ports above belong to it.
    _node: Node<SemService>,
}

impl SemServices {
    /// Opens (or creates) both services on a node of this process named `node`.
    pub fn open(domain: &Domain, node: &str) -> Result<Self, String> {
        let node_name = NodeName::new(node).map_err(|e| format!("node {node:?}: {e:?}"))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(domain.config())
            .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
            .create::<SemService>()
            .map_err(|e| format!("node {node:?} of the semaphore service type: {e:?}"))?;
        let name = service_name(domain.run_id(), "bench-sem/state");
        let service = ServiceName::new(&name).map_err(|e| format!("{name}: {e:?}"))?;
        let shape = domain.shape();
        let (p, e) = (shape.state().params, shape.state_event().params);
        let builder = node
            .service_builder(&service)
            .publish_subscribe::<[UavState]>()
            .user_header::<StateHeader>();
        let pubsub = with_params(builder, &p)
            .open_or_create()
            .map_err(|err| format!("{name} (publish-subscribe): {err:?}"))?;
        let event = node
            .service_builder(&service)
            .event()
            .max_notifiers(e.max_notifiers)
            .max_listeners(e.max_listeners)
            .max_nodes(e.max_nodes)
            .event_id_max_value(e.event_id_max_value)
            .open_or_create()
            .map_err(|err| format!("{name} (event): {err:?}"))?;
        Ok(Self {
            name,
            n: shape.n,
            pubsub,
            event,
            _node: node,
        })
    }

    fn port_error(&self, what: &str, e: &dyn Debug) -> String {
        format!("{} ({what}): {e:?}", self.name)
    }

    pub fn tx(&self) -> Result<SemTx, String> {
        let publisher = self
            .pubsub
            .publisher_builder()
            .initial_max_slice_len(self.n)
            .max_loaned_samples(1)
            .create()
            .map_err(|e| self.port_error("publisher", &e))?;
        let notifier = self
            .event
            .notifier_builder()
            .create()
            .map_err(|e| self.port_error("notifier", &e))?;
        Ok(SemTx {
            publisher,
            notifier,
        })
    }

    /// A subscriber and its listener; the listener first, as `Domain::state_rx` does, so that
    /// the plant, which starts when it counts the subscribers, wakes every one.
    pub fn rx(&self) -> Result<SemRx, String> {
        let listener = self
            .event
            .listener_builder()
            .create()
            .map_err(|e| self.port_error("listener", &e))?;
        let subscriber = self
            .pubsub
            .subscriber_builder()
            .buffer_size(AGENT_BUFFER)
            .create()
            .map_err(|e| self.port_error("subscriber", &e))?;
        Ok(SemRx {
            subscriber,
            listener,
        })
    }

    pub fn subscribers(&self) -> usize {
        self.pubsub.dynamic_config().number_of_subscribers()
    }
}

/// The plant's ports of the semaphore services.
pub struct SemTx {
    publisher: Publisher<SemService, [UavState], StateHeader>,
    notifier: Notifier<SemService>,
}

impl SemTx {
    /// The steps of `StateTx::publish`, on this service type: loan `n` entries, write entry `i`
    /// as `entry(i)`, write the header (`n`, `publish_ns` stamped), send, notify. The one place
    /// to adapt when the payload changes.
    pub fn publish(
        &self,
        head: StateHeader,
        n: usize,
        entry: impl FnMut(usize) -> UavState,
    ) -> Result<(), String> {
        let sample = self
            .publisher
            .loan_slice_uninit(n)
            .map_err(|e| format!("loan: {e:?}"))?;
        let mut sample = sample.write_from_fn(entry);
        *sample.user_header_mut() = StateHeader {
            n: n as u32,
            publish_ns: monotonic_ns(),
            ..head
        };
        sample.send().map_err(|e| format!("send: {e:?}"))?;
        self.notifier
            .notify()
            .map_err(|e| format!("notify: {e:?}"))?;
        Ok(())
    }
}

/// A reader's ports of the semaphore services.
pub struct SemRx {
    subscriber: Subscriber<SemService, [UavState], StateHeader>,
    listener: Listener<SemService>,
}

impl SemRx {
    /// Hands every buffered sample to `f`, oldest first; returns how many. The one place to adapt
    /// when the payload changes.
    pub fn drain(&self, mut f: impl FnMut(&StateHeader, &[UavState])) -> Result<usize, String> {
        let mut count = 0;
        while let Some(s) = self
            .subscriber
            .receive()
            .map_err(|e| format!("receive (semaphore service): {e:?}"))?
        {
            f(s.user_header(), s.payload());
            count += 1;
        }
        Ok(count)
    }

    /// Blocks in `sem_wait` until notified (or a pending notification is taken); `false` if a
    /// signal interrupted it. No time-out: the semaphore's timed wait in iceoryx2 0.10 is an
    /// adaptive busy wait (10 000 `sched_yield`s first), which a reader must not do.
    pub fn block(&self) -> Result<bool, String> {
        match self.listener.blocking_wait(|_| {}) {
            Ok(_) => Ok(true),
            Err(ListenerWaitError::InterruptSignal) => Ok(false),
            Err(e) => Err(format!("waiting on the semaphore event: {e:?}")),
        }
    }

    /// Takes a pending notification without blocking.
    pub fn take_pending(&self) -> Result<(), String> {
        self.listener
            .try_wait(|_| {})
            .map(|_| ())
            .map_err(|e| format!("draining the semaphore event: {e:?}"))
    }
}
