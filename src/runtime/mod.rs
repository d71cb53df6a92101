//! Process and thread settings that libtorch's CPU kernels run faster under: glibc malloc's
//! retention of freed blocks (`allocator`) and flushing subnormal floats to zero (`denormals`).
//! Neither changes a result; both are applied by the entry points and the threads that compute.

mod allocator;
mod denormals;

pub use allocator::keep_freed_memory;
pub use denormals::flush_denormals;
