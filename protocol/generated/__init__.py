"""Code generated from protocol/balancebot.xml. Import protocol.messages instead."""
