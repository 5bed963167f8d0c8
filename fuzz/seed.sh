#!/bin/sh
# Writes a small seed corpus for each target into corpus/<target>/ (git-ignored;
# the fuzzer then grows it). Run from this folder: ./seed.sh
set -e
cd "$(dirname "$0")"
seed() { mkdir -p "corpus/$1"; printf '%b' "$3" > "corpus/$1/seed-$2"; }

seed sim_command ver 'I3=2 I6=1 VER CID TYPE CPU'
seed sim_command motor '#1O20 SIM STEP 100 #1P #1V #1F'
seed sim_command mvar 'M1->X:$78000,0,24,S M2->Y:$C0,0,24 M1 M2=5 M2'
seed sim_command plc 'OPEN PLC 3 CLEAR IF (P1<10) P1=P1+1 ENDIF CLOSE I5=3 ENABLE PLC 3 SIM STEP 20 P1 LIST PLC 3'
seed sim_command vars 'P1=3 P2=P1*2/7 Q3=SQRT(ABS(P2)) P2 Q3 I10 I3 I6'
seed sim_command fault 'SIM FAULT DROP 1 SIM FAULT ENCODER 2 ON SIM STATE 3 SIM TIME SIM CYCLES'
seed sim_command save 'I3=1 SAVE $$$ I3'
seed sim_command lines 'P1=1\rP2=2\nP3\0P4'

seed sim_plc count 'P1=P1+1'
seed sim_plc ifelse 'IF (P1<10) P1=P1+1 ELSE P1=0 ENDIF'
seed sim_plc nested 'IF (P1=0 AND P2!>3) IF (Q1!<2 OR Q2!=1) P2=ABS(-P2)%3 ENDIF ELSE P3=INT(P3/2) ENDIF'
seed sim_plc mvar 'M10->Y:$C0,0,24 P1=M10 M10=P1+1'
seed sim_plc while 'P1=0 WHILE (P1<5) P1=P1+1 ENDWHILE'
seed sim_plc cmd 'CMD"P7=7 #1O5" IF (P7=7) P8=1 ENDIF'
seed sim_plc lines 'P1=1\rP2=SQRT(P1)\nIF (P2>0)\0P3=P2*-1\rENDIF'

seed operator_line status '{"jsonrpc":"2.0","id":1,"method":"status"}'
seed operator_line session '{"jsonrpc":"2.0","id":1,"method":"enable"}\n{"jsonrpc":"2.0","id":2,"method":"run","params":{"trajectory":"dip"}}\n{"jsonrpc":"2.0","id":"s","method":"stop"}\n{"jsonrpc":"2.0","method":"estop"}\n{"jsonrpc":"2.0","id":3,"method":"reset"}'
seed operator_line gains '{"jsonrpc":"2.0","id":4,"method":"gains.get","params":{"controller":"absmc-ndo"}}\n{"jsonrpc":"2.0","id":5,"method":"gains.set","params":{"controller":"bc","gains":{"c1":[1,1,1,1,1,1],"c2":[2,2,2,2,2,2]}}}'
seed operator_line controller '{"jsonrpc":"2.0","id":6,"method":"controller.set","params":{"controller":"absmc"}}'
seed operator_line pmac '{"jsonrpc":"2.0","id":7,"method":"pmac.command","params":{"command":"I10"}}'
seed operator_line subscribe '{"jsonrpc":"2.0","id":8,"method":"subscribe","params":{"rate_hz":10}}\n{"jsonrpc":"2.0","id":9,"method":"unsubscribe","params":{"subscription":1}}\n{"jsonrpc":"2.0","id":null,"method":"methods"}'
seed operator_line bad '{"jsonrpc":"1.0","id":[1],"method":"status","params":[1]}'

mkdir -p corpus/config_load
{ printf '\0'; cat ../config/hcm-gateway.toml; } > corpus/config_load/seed-gateway
{ printf '\1'; cat ../config/hcm.toml; } > corpus/config_load/seed-hcm
