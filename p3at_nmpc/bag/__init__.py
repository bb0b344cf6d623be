"""
rosbag2 (MCAP) bags without rosbag2: writer, repair after a crash, and an independent reader.

Everything here works on CDR bytes and plain Python descriptions of topics and QoS, so it never
imports rclpy: :mod:`.writer` writes a bag directory that ``ros2 bag`` (Jazzy) opens,
:mod:`.repair` completes the file of a recorder that was killed, :mod:`.msgdefs` builds the
message definitions and type hashes from the installed interface packages, and :mod:`.reader`
reads bags back through ``rosbags``, which shares no code with the writer.
"""
