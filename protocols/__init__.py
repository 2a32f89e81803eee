"""Sans-I/O codecs (bytes in, typed messages out) and the ERS-7 body model.

No sockets, threads or clocks live here.
"""
