"""What crosses the network and how: the Zenoh key layout, the message format (msgpack maps and their JSON
Schemas), sessions, credentials and the router's access rules, and a client's way into a run."""
