from sim_harness.cli.main import console

console()
