"""Generated stubs of the linkavoid.v1 API (tools/generate_proto.py); do not edit."""
