"""The ROS 2 wire format, one room for the MCAP reader and every writer.

:mod:`.msgdefs` holds the ``.msg`` texts of the message types read and written (and the full
definitions an MCAP schema carries); :mod:`.cdr` the little-endian CDR decoders (one message or a
uniform batch) and encoders.
"""
