"""Recordings and the tools over them: the MCAP layer (writer, reader, recover), the recorder process,
replay, verify, metrics, the paper's figures, and the Foxglove scene (export and the live viewer)."""
