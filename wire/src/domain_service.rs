//! The iceoryx2 service type of a deployed gripper's domain: every resource a file under the
//! domain directory, none in `/dev/shm`.
//!
//! iceoryx2's `ipc::Service` keeps its shared memory (data segments, connections, dynamic
//! service configs, event state, the node counter) in POSIX shared memory, which Linux puts in
//! `/dev/shm`: a world-listable, world-writable (sticky) tmpfs. There a non-member saw each
//! new client's segment names and squatted them before the client could (issue #22); a member
//! could not remove another member's leftovers (the sticky bit), so dead and even cleanly
//! ended clients leaked their segments and their connection slots; and anyone could fill the
//! tmpfs. iceoryx2-cal 0.10 has a file-backed implementation of each of those concepts; this
//! type picks them, and with the domain's root path (`<dir>/iox2/`) every file lives in a
//! directory that only the group may list or write, on a tmpfs of its own size (the
//! deployed `/run/microgrip` mount). The static storage, the node monitoring and the event
//! sockets were files already. Everything else is iceoryx2's own `ipc::Service`.
//!
//! The default domain (a development machine, one user) keeps `ipc::Service`: iceoryx2's own
//! tools and language bindings speak it there.

use core::fmt::Debug;
use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use iceoryx2_bb_lock_free::mpmc::counting_bit_set::RelocatableCountingBitSet;
use iceoryx2_cal::event::trigger::State;
use iceoryx2_cal::event::trigger::unix_datagram_socket::GenericUnixDatagramSocketTrigger;
use iceoryx2_cal::shm_allocator::bump_allocator::BumpAllocator;
use iceoryx2_cal::shm_allocator::pool_allocator::PoolAllocator;
use iceoryx2_cal::*;

/// A gripper domain's services: iceoryx2's `ipc::Service` with every shared-memory concept
/// file-backed under the domain's root path.
#[derive(Debug, Clone)]
pub struct DomainService {}

type FileMemory<A> = shared_memory::file::Memory<A>;

impl iceoryx2::service::Service for DomainService {
    type StaticStorage = static_storage::recommended::Ipc;
    type ConfigSerializer = serialize::recommended::Recommended;
    type PersistentDynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
        dynamic_storage::file::Storage<T>;
    type Bag = bag::recommended::Recommended;
    type DynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
        dynamic_storage::file::Storage<T>;
    type ServiceNameHasher = hash::recommended::Recommended;
    type SharedMemory = FileMemory<PoolAllocator>;
    type ResizableSharedMemory =
        resizable_shared_memory::dynamic::DynamicMemory<PoolAllocator, FileMemory<PoolAllocator>>;
    type Connection = zero_copy_connection::file::Connection;
    type Event = GenericUnixDatagramSocketTrigger<
        RelocatableCountingBitSet,
        dynamic_storage::file::Storage<State<RelocatableCountingBitSet, ()>>,
    >;
    type Monitoring = monitoring::recommended::Ipc;
    type Reactor = reactor::recommended::Ipc;
    type ArcThreadSafetyPolicy<T: Send + Debug + Abandonable> =
        arc_sync_policy::single_threaded::SingleThreaded<T>;
    type BlackboardMgmt<KeyType: Send + Sync + Debug + ZeroCopySend + 'static> =
        dynamic_storage::file::Storage<KeyType>;
    type BlackboardPayload = FileMemory<BumpAllocator>;
    type UniqueId = iceoryx2::unique_id_generator::unique_system_id::UniqueSystemId;
}

impl iceoryx2::service::internal::ServiceInternal<DomainService> for DomainService {}
