"""The checksums of mlin's files: FNV-1a 64 (the checkpoint's body,
coordinator/run_store.cc; common/math/fnv.h) and CRC-32C, Castagnoli, with
TFRecord's masking (the TensorBoard event files of --tensorboard_dir)."""

FNV_OFFSET = 0xcbf29ce484222325
FNV_PRIME = 0x100000001b3
_MASK64 = 0xffffffffffffffff


def fnv1a64(data, h=FNV_OFFSET):
    """FNV-1a 64 of `data` (bytes), continuing from `h`."""
    for b in bytes(data):
        h = ((h ^ b) * FNV_PRIME) & _MASK64
    return h


def _crc32c_table():
    table = []
    for n in range(256):
        c = n
        for _ in range(8):
            c = (c >> 1) ^ (0x82F63B78 if c & 1 else 0)  # reflected Castagnoli
        table.append(c)
    return table


_CRC32C = _crc32c_table()


def crc32c(data, crc=0):
    """CRC-32C (Castagnoli; iSCSI, ext4, TFRecord) of `data`, continuing
    from `crc` (a previous call's answer)."""
    c = crc ^ 0xFFFFFFFF
    for b in bytes(data):
        c = _CRC32C[(c ^ b) & 0xFF] ^ (c >> 8)
    return c ^ 0xFFFFFFFF


def masked_crc32c(data):
    """TFRecord's masked CRC-32C: rotated right by 15 bits plus a constant,
    so that a CRC of data that holds CRCs is not trivially related."""
    c = crc32c(data)
    return (((c >> 15) | (c << 17)) + 0xa282ead8) & 0xFFFFFFFF
