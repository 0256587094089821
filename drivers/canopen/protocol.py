"""CANopen (CiA 301) identifiers and codes that the client and the server both speak.

The daemon's driver (drivers/canopen/drives.py), the drive emulator
(sim/hardware/drive_emulator.py) and the bus monitor (sim/hardware/bus_monitor.py) read
their COB-IDs, object indices and codes from here, as canopen's sdo/ package shares its
constants between SdoClient and SdoServer. Values: reference/protocols.md.
drivers/canopen/cia402.py builds the device profile (state machine, PDO payloads) on these.
"""

from __future__ import annotations

from enum import IntEnum

# ---- COB-IDs: function code + node id (the predefined connection set) ------------------

NODE_ID_MASK = 0x7F  # COB-ID bits 6..0: the node id
COB_NMT = 0x000
COB_SYNC = 0x080
COB_EMCY = 0x080  # + node id (SYNC is 0x080 itself: node ids start at 1)
COB_TPDO1 = 0x180
COB_RPDO1 = 0x200
COB_TPDO2 = 0x280
COB_SDO_TX = 0x580  # server → client (the drive's response)
COB_SDO_RX = 0x600  # client → server (the daemon's request)
COB_HEARTBEAT = 0x700  # NMT error control
COB_ID_INVALID = 0x80000000  # PDO COB-ID bit 31: PDO disabled


def cob_id(function_code: int, node_id: int) -> int:
    """The default COB-ID of one node's object: function code + node id (1..127)."""
    if not 1 <= node_id <= NODE_ID_MASK:
        raise ValueError(f"node id {node_id} outside 1..127")
    return function_code + node_id


# ---- NMT ----------------------------------------------------------------------------

NMT_START = 0x01  # command: start remote node (→ operational)
NMT_PRE_OPERATIONAL = 0x80  # command: enter pre-operational
NMT_STATE_OPERATIONAL = 0x05  # heartbeat payload

# ---- object indices (communication profile, then CiA 402 device profile) ---------------

class Od(IntEnum):
    """Object dictionary indices the daemon writes or reads and the emulator serves."""

    DEVICE_TYPE = 0x1000
    ERROR_REGISTER = 0x1001
    CONSUMER_HEARTBEAT = 0x1016  # sub 1: producer node id << 16 | time in ms
    PRODUCER_HEARTBEAT = 0x1017  # ms
    RPDO1_COMM = 0x1400
    RPDO1_MAPPING = 0x1600
    TPDO1_COMM = 0x1800
    TPDO2_COMM = 0x1801
    TPDO1_MAPPING = 0x1A00
    TPDO2_MAPPING = 0x1A01
    ABORT_CONNECTION = 0x6007  # action on heartbeat or RPDO loss
    ERROR_CODE = 0x603F
    CONTROLWORD = 0x6040
    STATUSWORD = 0x6041
    DISABLE_OPERATION_OPTION = 0x605C
    FAULT_REACTION_OPTION = 0x605E
    MODES = 0x6060
    MODES_DISPLAY = 0x6061
    POSITION_ACTUAL = 0x6064
    VELOCITY_ACTUAL = 0x606C
    PROFILE_ACCEL = 0x6083
    PROFILE_DECEL = 0x6084
    QUICK_STOP_DECEL = 0x6085
    TARGET_VELOCITY = 0x60FF


PDO_MAPPING_OFFSET = 0x200  # a PDO's mapping record sits 0x200 above its communication one

# ---- values written to or read from those objects ---------------------------------------

CIA402_PROFILE = 402  # low 16 bits of the device type (0x1000)
ABORT_QUICK_STOP = 3  # 0x6007: 1 fault, 2 disable voltage, 3 quick stop
TRANSMISSION_SYNC_EVERY = 1  # PDO transmission type 1..240: every n-th SYNC
TRANSMISSION_EVENT = 255  # 254/255: on change and on the event timer

EMCY_HEARTBEAT_LOST = 0x8130  # life guard / heartbeat error
EMCY_OVERCURRENT = 0x2310
ERROR_REGISTER_GENERIC = 0x01
ERROR_REGISTER_COMMUNICATION = 0x10
