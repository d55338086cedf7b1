"""What flexsim reads and writes: controller files and records, rig logs, rerun recordings, figures."""
