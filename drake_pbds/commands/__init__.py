"""The ``drake-pbds`` commands: each parses its arguments, calls the layers
below and prints; bad input is one line naming the file and the key, exit 2."""
