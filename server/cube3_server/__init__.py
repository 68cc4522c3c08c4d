"""The Cube-3 host: gRPC servicers, sessions, datasets, acquisition and encoding."""
