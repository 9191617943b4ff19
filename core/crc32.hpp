// CRC-32 (IEEE 802.3, as zlib's crc32): the checksum of the scanner's line
// records and of the session store's records.
#pragma once

#include <cstdint>
#include <span>

namespace scanrig {

// `crc` continues an earlier value, so a record can be summed in pieces.
uint32_t crc32(std::span<const uint8_t> bytes, uint32_t crc = 0);

}  // namespace scanrig
