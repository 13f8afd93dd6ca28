"""`demcal`: the command line client; it talks to the API over HTTP."""
