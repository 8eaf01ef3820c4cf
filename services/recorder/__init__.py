"""Recording (`uwbf record FILE.mcap`) and replay (`uwbf replay FILE`) of every sample, in MCAP."""
