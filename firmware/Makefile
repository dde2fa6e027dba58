# Builds the reference firmware with Debian's avr-gcc and the Arduino core sources of
# arduino-core-avr, for an Arduino Uno (ATmega328P) and a Mega 2560 (ATmega2560), both
# 16 MHz, and the simavr harness (sim/ocm_sim.c). `make firmware` / `make test-firmware`
# at the top call this.
#
# Outputs: build/<board>/ocm_board.elf/.hex (OCM/1) and size.txt (avr-size),
# build/uno/ocm_board_ocm2.elf (the same sketch announcing OCM/2, for the host's
# version-refusal test), build/ocm_sim (the harness).

ARDUINO_AVR ?= /usr/share/arduino/hardware/arduino/avr
CORE        := $(ARDUINO_AVR)/cores/arduino
BOARD       ?= uno
ifeq ($(BOARD),mega)
MCU := atmega2560
VARIANT := $(ARDUINO_AVR)/variants/mega
BOARD_DEF := -DARDUINO_AVR_MEGA2560
else
MCU := atmega328p
VARIANT := $(ARDUINO_AVR)/variants/standard
BOARD_DEF := -DARDUINO_AVR_UNO
endif
BUILD       := build/$(BOARD)
F_CPU       := 16000000L

CC      := avr-gcc
CXX     := avr-g++
AR      := avr-gcc-ar
OBJCOPY := avr-objcopy
SIZE    := avr-size

# Serial ring buffers: 256 B receive (two maximum-length host lines, 22 ms of input at
# 115200 baud, while a SENS is formatted and the ADC converts) and 128 B transmit
# (a SENS + an ACK/HB/ERR reply without blocking the loop); the core's defaults are 64.
DEFS     := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DARDUINO=10807 $(BOARD_DEF) -DARDUINO_ARCH_AVR \
            -DSERIAL_RX_BUFFER_SIZE=256 -DSERIAL_TX_BUFFER_SIZE=128
INCLUDES := -I$(CORE) -I$(VARIANT)
CFLAGS   := -Os -g -ffunction-sections -fdata-sections $(DEFS) $(INCLUDES)
CXXFLAGS := $(CFLAGS) -std=gnu++11 -fno-exceptions -fno-threadsafe-statics -fpermissive
SKETCH_FLAGS := -Wall -Wextra -Werror
LDFLAGS  := -Os -g -mmcu=$(MCU) -Wl,--gc-sections

CORE_C   := $(wildcard $(CORE)/*.c)
CORE_CXX := $(wildcard $(CORE)/*.cpp)
CORE_S   := $(wildcard $(CORE)/*.S)
CORE_OBJ := $(patsubst $(CORE)/%,$(BUILD)/core/%.o,$(CORE_C) $(CORE_CXX) $(CORE_S))

.PHONY: all board clean
all: build/ocm_sim
	$(MAKE) --no-print-directory BOARD=uno board $(BUILD)/ocm_board_ocm2.elf
	$(MAKE) --no-print-directory BOARD=mega board

board: $(BUILD)/ocm_board.hex $(BUILD)/size.txt

$(BUILD)/core/%.c.o: $(CORE)/%.c
	@mkdir -p $(@D)
	$(CC) $(CFLAGS) -std=gnu11 -w -c $< -o $@
# Debian's avr-gcc 5.4 <float.h> defines DECIMAL_DIG for C only; WString.cpp (compiled
# in but unused by the sketch) needs it: the value for IEEE double.
$(BUILD)/core/WString.cpp.o: CXXFLAGS += -DDECIMAL_DIG=17
$(BUILD)/core/%.cpp.o: $(CORE)/%.cpp
	@mkdir -p $(@D)
	$(CXX) $(CXXFLAGS) -w -c $< -o $@
$(BUILD)/core/%.S.o: $(CORE)/%.S
	@mkdir -p $(@D)
	$(CC) $(CFLAGS) -x assembler-with-cpp -c $< -o $@
$(BUILD)/core.a: $(CORE_OBJ)
	rm -f $@
	$(AR) rcs $@ $^

$(BUILD)/ocm_board.o: ocm_board/ocm_board.ino Makefile
	@mkdir -p $(@D)
	$(CXX) $(CXXFLAGS) $(SKETCH_FLAGS) -x c++ -c $< -o $@
$(BUILD)/ocm_board_ocm2.o: ocm_board/ocm_board.ino Makefile
	@mkdir -p $(@D)
	$(CXX) $(CXXFLAGS) $(SKETCH_FLAGS) -DOCM_VERSION='"OCM/2"' -x c++ -c $< -o $@
$(BUILD)/%.elf: $(BUILD)/%.o $(BUILD)/core.a
	@mkdir -p $(@D)
	$(CC) $(LDFLAGS) $< $(BUILD)/core.a -lm -o $@
$(BUILD)/%.hex: $(BUILD)/%.elf
	$(OBJCOPY) -O ihex -R .eeprom $< $@
$(BUILD)/size.txt: $(BUILD)/ocm_board.elf
	$(SIZE) -A $< > $@
	$(SIZE) -C --mcu=$(MCU) $< | tee -a $@

build/ocm_sim: sim/ocm_sim.c Makefile
	@mkdir -p $(@D)
	gcc -O2 -Wall -Wextra -Werror -std=gnu11 -I/usr/include/simavr $< -o $@ \
	    -lsimavr -lsimavrparts -lelf -lutil -lpthread -lm

clean:
	rm -rf build
