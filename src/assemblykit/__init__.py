"""assemblykit."""
