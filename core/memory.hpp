#pragma once

namespace scanrig {

// Keeps the memory of freed image buffers in the process for the next one,
// instead of handing it back to the kernel at each free. A registration
// allocates and frees full-size images (distance maps, re-projections, grid
// temporaries) by the dozen; with glibc's defaults each of them is a fresh
// mapping that the kernel zeroes page by page when it is first touched,
// which measured 15 % of a registration (docs/development.md). The peak
// rose 3.5 %: what is kept is mostly what the peak already used. Returns
// false where the C library does not offer it (non-glibc): nothing changes.
bool keep_freed_image_memory();

}  // namespace scanrig
