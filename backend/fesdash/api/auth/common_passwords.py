"""The most common passwords and the words they are built on, for ``passwords.password_problem``.

Chosen by hand from the top of public password-frequency lists (breach corpora), plus this station's own
vocabulary (fesdash, clinic, stroke, ...). Passwords shorter than 12 characters are refused by length
already, so the first list holds the common long ones; the second holds the words that common passwords
dress with digits and symbols (``Summer2024!``, ``p@ssw0rd123``). All entries are lower case, letters and
digits only: the check compares the password the same way (case, separators and symbols dropped).
"""

from __future__ import annotations


def _words(text: str) -> frozenset[str]:
    return frozenset(text.split())


#: Whole passwords (letters and digits, lower case).
COMMON_PASSWORDS: frozenset[str] = _words("""
000000000000 098765432109 111111111111 121212121212 123123123123 123456789012 1234567890123
12345678901234 1234567890qwerty 123456789abc 123qweasdzxc 147258369147 159357159357 1a2b3c4d5e6f
1q2w3e4r5t6y 1q2w3e4r5t6y7u 1qa2ws3ed4rf 1qaz2wsx 1qaz2wsx3edc 1qaz2wsx3edc4rfv 1qazxsw2 741852963741
963852741963 987654321098 a1b2c3d4e5f6 aaaaaaaaaaaa abc123abc123 abcabcabcabc admin123456 adminadmin123
administrator administrator1 adminpassword arsenalfc asdfasdfasdf asdfghjkl123 baseball123 batman123
changeme123 changemeplease chelseafc correcthorsebattery correcthorsebatterystaple dragon123456
football123 goodmorning happybirthday helloworld123 iamthebest iloveyou123 iloveyoubaby iloveyouforever
iloveyousomuch letmein123456 letmeinnow letmeinplease liverpoolfc manchesterunited master123456
michaeljordan mnbvcxz12345 monkey123456 mypasswordis opensesame123 passw0rd1234 password1234
password12345 password123456 passwordpassword poiuytrewq123 pokemon123 princess123 q1w2e3r4t5y6
qazwsxedcrfv qazwsxedcrfvtgb qweasdzxc123 qwerty123456 qwerty12345678 qwerty1234567890 qwertyqwerty
qwertyuiop123 qwertyuiopasdf qwertyuiopasdfghjkl realmadrid shadow123456 starwars123 sunshine123
superman123 thisismypassword trustno1trustno1 welcome123456 welcomehome welcometothejungle
whateverwhatever zaq12wsx zaq1xsw2cde3 zaq1zaq1 zxcvbnm123456
""")

#: Base words: a password that is one of these with digits or symbols around it is common.
COMMON_WORDS: frozenset[str] = _words("""
1q2w3e 1q2w3e4r 1q2w3e4r5t abc abc123 abcd abcd1234 abcde abcdef abcdefg abcdefgh abcdefghi abcdefghij
abracadabra access accessgranted admin adminadmin administrator alexander amanda america andrew android
angel angel1 anthony anything apple apple123 april arsenal asdf asdfasdf asdfgh asdfghjkl ashley audi
august australia autumn azerty baby babyboy babygirl banana barcelona baseball basketball batman beer
berlin birthday blessed blink bmw buster butterfly canada changeit changeme charlie cheese chelsea
cherry china chocolate christ christmas christopher clinic coffee computer cookie corvette cowboys
daniel darling december default demo diamond doctor dolphin dragon eagle electrode elizabeth england
espana everyone facebook faith falcon family february ferrari fesdash flower football fortnite france
freedom friday germany ginger gmail god golden golf goodluck goodmorning goodnight google guest
happybirthday harley harrypotter heaven hello hellohello helloworld hithere hockey hogwarts holiday
honda honey hope hospital hotmail hottie hunter iloveu iloveyou iloveyou1 india instagram internet
iphone ironman italia january jennifer jessica jesus jordan joshua july june justice juventus killer
lakers letmein letmein1 letmeinplease liberty linkedin lion liverpool lkjhgfdsa login logon london love
lovely loveme lover loveyou madrid maggie manchester manutd march mario master matrix matthew mercedes
michael michelle microsoft minecraft mnbvcxz monday monkey mustang mypassword newpassword nicole
nopassword nothing november nurse october oldpassword opensesame orange outlook p4ssw0rd pa55w0rd
pa55word paris pass passpass passw0rd passwd password password1 patient patriots pepper phoenix physio
pikachu pineapple poiuytrewq pokemon porsche princess princess1 private purple pussy q1w2e3r4 qazwsx
qazwsxedc qweasd qweasdzxc qwer qwerty qwerty1 qwerty123 qwertyui qwertyuiop qwertz rainbow ranger rehab
robert roblox rockstar root samantha samsung secret secure securepassword security september sexy shadow
silver soccer soccer1 someone something spiderman spring startrek starwars steelers stimulation
strawberry stroke strongpassword summer sunday sunflower sunshine superman supersecret superstar
sweetheart sweetie tennis test test123 tester testing therapy thisismypassword thomas tiger toor
topsecret toyota trustno trustnoone tuesday twitter user username vodka warriors welcome welcome1
welcomeback whatever whatever1 whatsup whiskey william windows winter word wsxedc yahoo yankees yellow
yourpassword zaq1 zaqwsx zelda zxcvbn zxcvbnm
""")
