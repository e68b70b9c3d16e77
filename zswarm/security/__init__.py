"""Security of a deployed swarm: access-control configs (`acl`, `zswarm acl` in
`acl_command`), TLS certificates and credentials (`certs`),
the world's attestation of sightings (`attest`) and the plausibility checks
on what agents say (`plausible`). docs/deployment.md, section Security.

Needs the `cryptography` package (the `secure` extra).
"""
