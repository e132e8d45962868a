"""A run's recording and what reads it: the channels, their payloads, run.mcap's writer and
reader, the live view over the Foxglove WebSocket protocol, replay and export."""
